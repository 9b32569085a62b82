"""cooling_system's checkpoint (CheckpointFile): two slots written in turn, a save cut short is never read."""
from __future__ import annotations

import numpy as np

from intarder_ros.nodes.cooling_system import CKPT_MAGIC, CheckpointFile, read_checkpoint, write_checkpoint

X, Y = np.arange(9030.0), np.arange(20.0)


def test_the_newest_two_steps_are_read_back(tmp_path):
    f = CheckpointFile(str(tmp_path / "c.ckpt"), X.size, Y.size)
    for k in range(1, 6):
        f.save(k, X + k, Y - k, 0.5 * k)
    f.close()
    r = read_checkpoint(str(tmp_path / "c.ckpt"), X.shape, Y.shape)
    assert sorted(r) == [4, 5]
    x, y, e = r[5]
    assert np.array_equal(x, X + 5) and np.array_equal(y, Y - 5) and e == 2.5


def test_a_save_cut_short_leaves_the_step_before(tmp_path):
    """A kill inside the pwrite of step 5: its slot's closing step number is the old one (3): only 4 is read."""
    p = tmp_path / "c.ckpt"
    f = CheckpointFile(str(p), X.size, Y.size)
    for k in range(1, 6):
        f.save(k, X, Y, 0.0)
    f.close()
    a = np.frombuffer(p.read_bytes(), dtype=float, offset=len(CKPT_MAGIC)).copy()
    n = a.size // 2
    newest = 0 if a[0] == 5 else 1
    a[newest * n + n - 1] = 3.0  # what the slot held before: the save of 5 did not reach its end
    p.write_bytes(CKPT_MAGIC + a.tobytes())
    assert sorted(read_checkpoint(str(p), X.shape, Y.shape)) == [4]


def test_a_checkpoint_of_other_sizes_is_not_read(tmp_path):
    p = str(tmp_path / "c.ckpt")
    write_checkpoint(p, (65, X, Y, 1.0), (64, X, Y, 0.5))
    assert sorted(read_checkpoint(p, X.shape, Y.shape)) == [64, 65]
    assert read_checkpoint(p, (X.size - 1,), Y.shape) == {}
