"""The rosbag2 export's metadata (a real ROS distribution), its IMU topic as the Kalibr export
names it, and the check that an export does not land inside its dataset, through links too."""

from __future__ import annotations

import os
import sqlite3

import pytest
import yaml
from click.testing import CliRunner

from imusim.cli import main
from imusim.formats import ExportError, export
from imusim.pipeline import generate

pytest.importorskip("rosbags")
from rosbags.rosbag2 import Reader  # noqa: E402

STILL = {
    "vehicle": "static",
    "imu_rate_hz": 20,
    "initial": {"lat_deg": 10, "lon_deg": 20, "alt_m": 5},
    "segments": [{"hold": {"duration_s": 2}}],
    "imu": {"grade": "automotive"},
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return generate(STILL, tmp_path_factory.mktemp("ros") / "still")


def _tree(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_the_bag_names_the_ros_distribution_of_its_messages(dataset, tmp_path, storage):
    out = export(dataset, "rosbag2", tmp_path / "bag", storage=storage, quiet=True)
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == "jazzy"  # the bag carries Jazzy's definitions and hashes
    with Reader(out) as reader:
        assert reader.ros_distro == "jazzy"
        assert reader.message_count > 0
    (data,) = [p for p in out.iterdir() if p.suffix in (".mcap", ".db3")]
    if storage == "sqlite3":
        con = sqlite3.connect(data)
        try:
            assert con.execute("SELECT ros_distro FROM schema").fetchall() == [("jazzy",)]
            (text,) = con.execute("SELECT metadata FROM metadata").fetchone()
        finally:
            con.close()
        assert "ros_distro: jazzy" in text and "ros_distro: rosbags" not in text
    else:
        raw = data.read_bytes()  # the metadata record MCAP keeps outside its chunks
        assert b"ros_distro: jazzy" in raw and b"ros_distro: rosbags" not in raw


@pytest.mark.parametrize("orientation", ["none", "truth"])
def test_kalibr_names_the_imu_topic_of_the_bag(dataset, tmp_path, orientation):
    bag = export(dataset, "rosbag2", tmp_path / "bag", imu_orientation=orientation, quiet=True)
    with Reader(bag) as reader:
        imu_topics = [c.topic for c in reader.connections if c.msgtype == "sensor_msgs/msg/Imu"]
    kalibr = export(dataset, "kalibr", tmp_path / "k", imu_orientation=orientation, quiet=True)
    assert yaml.safe_load((kalibr / "imu.yaml").read_text())["rostopic"] == imu_topics[0]
    assert len(imu_topics) == 1


def test_kalibr_imu_orientation_from_the_command_line(dataset, tmp_path):
    r = CliRunner().invoke(
        main,
        ["export", str(dataset), "--format", "kalibr", "--imu-orientation", "truth",
         "--out", str(tmp_path / "k"), "--quiet"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    assert yaml.safe_load((tmp_path / "k" / "imu.yaml").read_text())["rostopic"] == "/imu/data"
    r = CliRunner().invoke(
        main,
        ["export", str(dataset), "--format", "kalibr", "--imu-orientation", "sideways",
         "--out", str(tmp_path / "k2")],
    )  # fmt: skip
    assert r.exit_code == 2 and "imu_orientation" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "k2").exists()


def test_an_export_into_the_dataset_through_a_link_is_refused(dataset, tmp_path):
    before = _tree(dataset)
    link = tmp_path / "link"
    os.symlink(dataset, link)
    # The output reached through a link to the dataset, and the dataset named by the link.
    for source, out in ((dataset, link / "csv"), (link, dataset / "csv"), (link, link / "x")):
        with pytest.raises(ExportError, match="inside the dataset folder"):
            export(source, "csv", out, quiet=True)
    assert _tree(dataset) == before
    # A link beside the dataset, to elsewhere, is fine.
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", tmp_path / "out_link")
    assert export(link, "csv", tmp_path / "out_link" / "csv", quiet=True).is_dir()
    assert _tree(dataset) == before
