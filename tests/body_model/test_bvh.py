"""BVH reader: hierarchy/channels/motion, FK, and errors naming file + problem."""
import numpy as np
import pytest

from gm_estimator.body.bvh import BvhError, bvh_fk, read_bvh

GOOD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 2 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0083333
0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 90
"""


def _write(tmp_path, text, name="clip.bvh", newline="\n"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


def test_parse_and_fk_hand_computed(tmp_path):
    b = read_bvh(_write(tmp_path, GOOD))
    assert b.names == ["Hips", "Arm", "Arm_End"] and b.num_frames == 2 and abs(b.fps - 120) < 0.01
    pos, rot = bvh_fk(b)
    assert np.allclose(pos[0], [[0, 0, 0], [1, 0, 0], [3, 0, 0]])
    # frame 1: root at (1,2,3) yawed 90 deg about Z: Arm at (1,2,3)+Rz(90)(1,0,0) = (1,3,3);
    # Arm's own Yrotation 90 turns its child (2,0,0) to (0,0,-2), then root Rz: (0,0,-2).
    assert np.allclose(pos[1], [[1, 2, 3], [1, 3, 3], [1, 3, 1]], atol=1e-9)


def test_mixed_crlf_lf(tmp_path):
    text = GOOD.replace("\n", "\r\n", 5)
    b = read_bvh(_write(tmp_path, text))
    assert b.num_frames == 2


def test_truncated_file(tmp_path):
    p = _write(tmp_path, GOOD[: GOOD.index("Frames")], "trunc.bvh")
    with pytest.raises(BvhError, match=r"trunc\.bvh.*truncated"):
        read_bvh(p)
    p = _write(tmp_path, GOOD.rsplit("\n", 2)[0] + "\n", "rows.bvh")  # drop the last motion row
    with pytest.raises(BvhError, match=r"rows\.bvh.*truncated"):
        read_bvh(p)
    p = _write(tmp_path, GOOD[:60], "hier.bvh")
    with pytest.raises(BvhError, match=r"hier\.bvh"):
        read_bvh(p)


def test_wrong_channel_count_in_row(tmp_path):
    p = _write(tmp_path, GOOD.replace("1 2 3 90 0 0 0 0 90", "1 2 3 90 0 0 0 0"), "chan.bvh")
    with pytest.raises(BvhError, match=r"chan\.bvh.*row 1 has 8 values, expected 9"):
        read_bvh(p)


def test_non_bvh_file(tmp_path):
    p = _write(tmp_path, "just some text\n", "notes.bvh")
    with pytest.raises(BvhError, match=r"notes\.bvh.*not a BVH"):
        read_bvh(p)
    p = tmp_path / "bin.bvh"
    p.write_bytes(bytes(range(256)))
    with pytest.raises(ValueError, match="bin.bvh"):  # BvhError is a ValueError
        read_bvh(p)


def test_non_finite_value(tmp_path):
    p = _write(tmp_path, GOOD.replace("1 2 3 90", "1 nan 3 90"), "nan.bvh")
    with pytest.raises(BvhError, match=r"nan\.bvh.*non-finite"):
        read_bvh(p)
