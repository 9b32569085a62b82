"""doc/can.md carries the DBC table as generated from the DBC, and the config installs."""
from pathlib import Path

import pytest

from intarder_ros.can.config import load_role_config
from intarder_ros.can.dbc import load as load_codec

ROOT = Path(__file__).resolve().parents[2]


def test_doc_table_matches_dbc():
    doc = (ROOT / "doc" / "can.md").read_text(encoding="utf-8")
    assert load_codec().markdown_table() in doc


def test_default_config_valid_for_both_roles():
    codec = load_codec()
    for role in ("plant", "ecu"):
        cfg = load_role_config(role)
        cfg.validate(codec)
        assert cfg.raw_passthrough is False
        assert cfg.timeout_s == 0.3


@pytest.mark.wallclock
def test_bench_runs_and_writes_json(tmp_path):
    import json

    from intarder_ros.can.bench import run

    out = tmp_path / "can.json"
    res = run(out, duration_s=0.5)
    data = json.loads(out.read_text())
    assert data["cycle"]["messages"]["ERC1@0x10"]["period_ms"] == 100.0
    assert data["codec_us"]["ERC1"]["decode_us"] > 0
    assert res["cycle"]["frames_per_s"] > 100
