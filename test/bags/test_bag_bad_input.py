"""Bad arguments of `bag preview` and `bag record`: exit 2 and one line naming the value and what is
valid, before the bag is read or a recorder starts; no traceback (issue 33)."""
import subprocess
import sys

import pytest

from intarder_ros.cli import main
from intarder_ros.live import layout


def one_line(capsys, *argv) -> str:
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert code == 2 and "Traceback" not in out + err, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("intarder: error: "), err
    return lines[0]


@pytest.fixture
def no_reading(monkeypatch):
    def read(*a, **k):
        raise AssertionError("the bag was read before --out was checked")

    monkeypatch.setattr(layout, "served_series", read)


@pytest.mark.parametrize("out, words", [
    ("missing_dir/p.png", ("missing_dir", "does not exist")),
    ("x.txt", ("'txt' not supported", ".png", ".pdf", ".svg")),
    ("noext", ("(no suffix)", ".png")),
])
def test_bag_preview_bad_out_is_refused_before_reading(sample_bag, tmp_path, capsys, no_reading, out, words):
    line = one_line(capsys, "bag", "preview", str(sample_bag), "--out", str(tmp_path / out))
    assert all(w in line for w in words), line


def test_bag_preview_of_a_missing_bag_is_one_line(tmp_path, capsys, no_reading):
    line = one_line(capsys, "bag", "preview", str(tmp_path / "nope"), "--out", str(tmp_path / "p.png"))
    assert "nope" in line and "no such bag" in line


def test_bag_preview_with_a_good_out_draws(sample_bag, tmp_path, capsys):
    assert main(["bag", "preview", str(sample_bag), "--out", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 1000


@pytest.mark.parametrize("duration", ["-5", "nan", "inf"])
def test_bag_record_bad_duration_is_refused_before_recording(tmp_path, duration):
    out = tmp_path / "bag"
    r = subprocess.run([sys.executable, "-m", "intarder_ros.cli", "bag", "record", str(out), "--duration", duration],
                       capture_output=True, text=True, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr + r.stdout, r.stderr
    assert lines[0] == f"intarder: error: --duration {float(duration)}: valid 0 .. 1e6 [s wall] (0: until Ctrl-C)"
    assert not out.exists(), "the recorder started"
