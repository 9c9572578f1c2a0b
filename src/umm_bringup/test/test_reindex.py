"""reindex_bag: a bag whose recorder was killed (no summary, no footer, no metadata.yaml, the
last chunk cut) or whose folder was renamed opens again in rosbags' AnyReader and in mcap's
seeking reader. The bag is written by the project's BagWriter; the kill is simulated by never
finishing the writer (the chunk in memory is lost, as with kill -9) and cutting the file."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from umm_bringup import ros2run
from umm_bringup.bag import BagWriter, qos_profile
from umm_bringup.reindex import ReindexError, reindex
from test_bag import clock, joint_state

ROOT = Path(__file__).resolve().parents[3]
N = 20000


def killed_bag(directory: Path, cut: int = 5000) -> int:
    """A recording killed mid-run: BagWriter never finished, the file cut ``cut`` bytes before
    its end (inside a chunk); returns how many /joint_states messages were written."""
    b = BagWriter(str(directory))
    b.add_topic("/joint_states", "sensor_msgs/msg/JointState", [qos_profile(depth=100)])
    b.add_topic("/clock", "rosgraph_msgs/msg/Clock", [qos_profile(depth=1, reliability="best_effort")])
    for k in range(1, N + 1):
        b.write("/joint_states", joint_state(k), log_time=k * 1_000_000, publish_time=k * 1_000_000)
        b.write("/clock", clock(k), log_time=k * 1_000_000)
    b._file.close()                     # the process dies: the chunk being filled never reaches the disk
    path = directory / f"{directory.name}_0.mcap"
    os.truncate(path, path.stat().st_size - cut)
    return N


def read_back(bag: Path):
    """(AnyReader's /joint_states positions, mcap seeking reader's count, metadata info)."""
    with AnyReader([bag]) as r:
        ks = [int(r.deserialize(raw, c.msgtype).position[0]) for c, _t, raw in r.messages()
              if c.topic == "/joint_states"]
        total = r.message_count
    n = 0
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            assert reader.get_summary() is not None
            n += sum(1 for _ in reader.iter_messages())
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return ks, total, n, info


def test_the_killed_bag_cannot_be_opened_before(tmp_path):
    d = tmp_path / "run"
    killed_bag(d)
    assert not (d / "metadata.yaml").exists()
    with open(d / "run_0.mcap", "rb") as f:
        with pytest.raises(Exception):
            list(make_reader(f).iter_messages())
    with pytest.raises(Exception):
        with AnyReader([d]) as r:
            list(r.messages())


@pytest.mark.parametrize("how", ["console_script", "python_module"])
def test_reindex_bag_recovers_a_killed_and_renamed_bag(tmp_path, how):
    d = tmp_path / "run"
    killed_bag(d)
    renamed = tmp_path / "renamed_run"
    os.rename(d, renamed)                           # the file keeps its name, run_0.mcap
    if how == "console_script":
        argv = [ros2run.executable_path("umm_bringup", "reindex_bag"), str(renamed)]
    else:
        argv = [sys.executable, "-m", "umm_bringup.reindex", str(renamed)]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ks, total, n_mcap, info = read_back(renamed)
    # every message of the complete chunks, in order; the cut chunk and the one in memory are lost
    assert 10000 <= len(ks) < N and ks == list(range(1, len(ks) + 1))
    assert total == n_mcap == info["message_count"]
    assert info["relative_file_paths"] == ["run_0.mcap"] and info["files"][0]["path"] == "run_0.mcap"
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts["/joint_states"] == len(ks) and set(counts) == {"/joint_states", "/clock"}
    assert "recovered" in info["custom_data"]["umm.reindexed"]
    assert f"{len(ks) + counts['/clock']} messages" in r.stdout


def test_reindex_a_finished_bag_after_a_rename_keeps_the_file(tmp_path):
    d = tmp_path / "done"
    with BagWriter(str(d)) as b:
        b.add_topic("/joint_states", "sensor_msgs/msg/JointState", [qos_profile()])
        for k in range(1, 101):
            b.write("/joint_states", joint_state(k), log_time=k)
        b.close(custom_data={"umm.lost_messages": "0"})
    os.rename(d, tmp_path / "moved")
    os.remove(tmp_path / "moved" / "metadata.yaml")       # and its metadata.yaml lost as well
    before = (tmp_path / "moved" / "done_0.mcap").read_bytes()
    info = reindex(str(tmp_path / "moved"))
    assert (tmp_path / "moved" / "done_0.mcap").read_bytes() == before      # complete: not rewritten
    ks, total, n_mcap, info2 = read_back(tmp_path / "moved")
    assert ks == list(range(1, 101)) and total == n_mcap == 100 == info["message_count"]
    assert info2["custom_data"] == {"umm.lost_messages": "0"}               # the recorder's, kept


def test_reindex_twice_is_harmless(tmp_path):
    d = tmp_path / "twice"
    killed_bag(d)
    first = reindex(str(d))
    second = reindex(str(d))
    assert first["message_count"] == second["message_count"] > 0
    assert read_back(d)[1] == first["message_count"]


def test_nothing_to_recover_is_a_clear_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReindexError, match="no .mcap file"):
        reindex(str(tmp_path / "empty"))
    r = subprocess.run([sys.executable, "-m", "umm_bringup.reindex", str(tmp_path / "nope")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and r.stderr.strip() == f"reindex_bag: {tmp_path / 'nope'}: not a directory"


def test_bag_module_reindex_still_works(tmp_path):
    d = tmp_path / "old_cli"
    killed_bag(d)
    r = subprocess.run([sys.executable, "-m", "umm_bringup.bag", "reindex", str(d)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert read_back(d)[1] > 0
