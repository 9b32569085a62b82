"""Damaged bags and unknown types: a one-line error naming the file or type, exit code 2."""
import os
import shutil

import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from intarder_ros.bags.errors import BagError
from intarder_ros.bags.export import export_csv
from intarder_ros.bags.info import bag_info
from intarder_ros.bags.player import message_class
from intarder_ros.bags.reader import open_bag
from intarder_ros.cli import main


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, err


def _copy(sample_bag, tmp_path, name):
    dst = tmp_path / name
    shutil.copytree(sample_bag, dst)
    return dst, dst / "sample.mcap"


def test_truncated_bag(sample_bag, tmp_path, capsys):
    bag, mcap = _copy(sample_bag, tmp_path, "truncated")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match="truncated"):
        open_bag(bag)
    code, err = run_cli(capsys, "bag", "info", str(bag))
    assert code == 2 and str(mcap) in err and "truncated" in err


def test_corrupted_chunk(sample_bag, tmp_path, capsys):
    bag, mcap = _copy(sample_bag, tmp_path, "corrupted")
    data = bytearray(mcap.read_bytes())
    middle = len(data) // 3
    data[middle:middle + 400] = os.urandom(400)
    mcap.write_bytes(bytes(data))
    code, err = run_cli(capsys, "bag", "export", str(bag), "--csv", str(tmp_path / "csv"))
    assert code == 2 and str(mcap) in err and "corrupted" in err


def test_corrupted_tail(sample_bag, tmp_path, capsys):
    bag, mcap = _copy(sample_bag, tmp_path, "tail")
    data = bytearray(mcap.read_bytes())
    data[-100:] = b"\xff" * 100
    mcap.write_bytes(bytes(data))
    code, err = run_cli(capsys, "bag", "info", str(bag))
    assert code == 2 and str(mcap) in err


def test_missing_metadata_names_it_and_the_storage_file_still_opens(sample_bag, tmp_path, capsys):
    bag, mcap = _copy(sample_bag, tmp_path, "nometa")
    (bag / "metadata.yaml").unlink()
    code, err = run_cli(capsys, "bag", "info", str(bag))
    assert code == 2 and str(bag / "metadata.yaml") in err and "missing" in err
    assert bag_info(mcap).message_count == bag_info(sample_bag).message_count  # the MCAP alone is complete


def test_broken_metadata(sample_bag, tmp_path, capsys):
    bag, _ = _copy(sample_bag, tmp_path, "badyaml")
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    code, err = run_cli(capsys, "bag", "info", str(bag))
    assert code == 2 and "metadata.yaml" in err


@pytest.mark.parametrize("content, words", [
    (b"rosbag2_bagfile_information: [\n", ["line 2, column 1", "not valid YAML", "expected the node content"]),
    (b"rosbag2_bagfile_information:\n  version: 9\n  version: 9\n",
     ["line 3, column 3", "duplicate key 'version'", "first given on line 2"]),
    (b"rosbag2_bagfile_information: {version: 9\n", ["line 2", "not valid YAML"]),
    (b"\xff\xfe\x00metadata", ["not UTF-8"]),
    (b"a: 1\n", ["not rosbag2 metadata", "rosbag2_bagfile_information"]),
], ids=["unclosed_list", "duplicate_key", "unclosed_mapping", "not_utf8", "no_rosbag2_key"])
def test_bad_metadata_yaml_is_one_line_with_file_and_line(sample_bag, tmp_path, capsys, content, words):
    bag, _ = _copy(sample_bag, tmp_path, "badmeta")
    (bag / "metadata.yaml").write_bytes(content)
    code, err = run_cli(capsys, "bag", "info", str(bag))
    err = err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith(f"intarder: error: {bag / 'metadata.yaml'}: "), err
    for w in words:
        assert w in err, err


def test_no_such_bag(tmp_path, capsys):
    code, err = run_cli(capsys, "bag", "info", str(tmp_path / "nothing"))
    assert code == 2 and str(tmp_path / "nothing") in err


def _bag_with_custom_type(path, msgdef):
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection("/thing", "my_pkg/msg/Thing", msgdef=msgdef, rihs01="RIHS01_" + "0" * 64)
    writer.write(conn, 1, b"\x00\x01\x00\x00\x00\x00\x00\x00")
    writer.close()


def test_unknown_type_without_definition(tmp_path, capsys):
    _bag_with_custom_type(tmp_path / "b", "this is not a message definition %%%")
    code, err = run_cli(capsys, "bag", "export", str(tmp_path / "b"), "--csv", str(tmp_path / "csv"))
    assert code == 2 and "my_pkg/msg/Thing" in err and "/thing" in err and "b.mcap" in err
    code, err = run_cli(capsys, "bag", "plot", str(tmp_path / "b"), "--out", str(tmp_path / "png"))
    assert code == 2 and "my_pkg/msg/Thing" in err
    assert bag_info(tmp_path / "b").topics[0].count == 1  # info needs no decoding


def test_unknown_type_with_a_definition_in_the_bag_is_exported(tmp_path):
    _bag_with_custom_type(tmp_path / "b", "int32 counter\n")
    (csv,) = export_csv(tmp_path / "b", tmp_path / "csv")
    assert csv.read_text().splitlines() == ["time [s],counter", "0.0,0.0"]


def test_player_rejects_types_that_are_not_installed(tmp_path):
    with pytest.raises(BagError, match="my_pkg/msg/Thing .*topic /thing"):
        message_class("my_pkg/msg/Thing", "/thing", tmp_path / "b.mcap")
    assert message_class("sensor_msgs/msg/JointState", "/js", tmp_path).__name__ == "JointState"
