"""The package's Fast DDS profile (nodes/dds_profile.py): quick discovery for our processes, never
over a profile of the user's own, and in-process delivery still on with it."""
import xml.etree.ElementTree as ET

from intarder_ros.nodes import dds_profile, intra
from intarder_ros.nodes.processes import ros_env

NS = {"d": "http://www.eprosima.com"}


def test_the_profile_only_adds_start_up_announcements():
    root = ET.parse(dds_profile.path()).getroot()
    (participant,) = root.findall("d:profiles/d:participant", NS)
    assert participant.get("is_default_profile") == "true"
    rtps = participant.find("d:rtps", NS)
    assert [c.tag.split("}")[1] for c in rtps] == ["builtin"]  # no transport, locators or discovery range
    ann = rtps.find("d:builtin/d:discovery_config/d:initialAnnouncements", NS)
    assert ann.find("d:count", NS).text == "30" and ann.find("d:period/d:nanosec", NS).text == "100000000"
    # the container's own profile announces the same way (and ignores its own endpoints)
    assert "<count>30</count>" in intra.IGNORE_LOCAL_XML and "<nanosec>100000000</nanosec>" in intra.IGNORE_LOCAL_XML


def test_processes_get_it_unless_a_profile_of_your_own_is_set(monkeypatch, tmp_path):
    for name in dds_profile.PROFILE_ENV:
        monkeypatch.delenv(name, raising=False)
    assert ros_env(12)["FASTDDS_DEFAULT_PROFILES_FILE"] == dds_profile.path()
    mine = tmp_path / "mine.xml"
    mine.write_text("<dds/>")
    for name in dds_profile.PROFILE_ENV:
        monkeypatch.setenv(name, str(mine))
        env = ros_env(12)
        assert env[name] == str(mine) and env.get("FASTDDS_DEFAULT_PROFILES_FILE", str(mine)) == str(mine)
        monkeypatch.delenv(name)


def test_in_process_delivery_stays_on_with_ours_and_off_with_yours(tmp_path):
    assert intra.why_not({"FASTDDS_DEFAULT_PROFILES_FILE": dds_profile.path()}) is None
    assert intra.why_not({}) is None
    reason = intra.why_not({"FASTRTPS_DEFAULT_PROFILES_FILE": str(tmp_path / "mine.xml")})
    assert reason and "a Fast DDS profile of your own" in reason
