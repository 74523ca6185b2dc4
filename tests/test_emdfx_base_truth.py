"""Truth track CSV: reading, checks, and the per-frame track (emdfx_base/truth.py)."""

import numpy as np
import pytest

from emdfx_base.errors import InputError
from emdfx_base.truth import read_truth, truth_track, write_truth
from studies.metrics import distance, hit_rate


def _write(tmp_path, text):
    p = tmp_path / "track.csv"
    p.write_text(text)
    return p


def test_read_truth_and_track(tmp_path):
    p = _write(tmp_path, "frame,row,col\n2,73,424\n3,73.5,421\n\n5,74,417\n")
    frames, pos = read_truth(p)
    assert frames.tolist() == [2, 3, 5]
    assert pos.tolist() == [[73, 424], [73.5, 421], [74, 417]]
    track = truth_track(frames, pos, n_frames=4, first_frame=2)
    assert track[0].tolist() == [73, 424] and track[1].tolist() == [73.5, 421]
    assert np.isnan(track[2]).all() and track[3].tolist() == [74, 417]
    # frames before the range and after it are dropped
    assert np.isnan(truth_track(frames, pos, n_frames=2, first_frame=4)[0]).all()


def test_write_read_round_trip(tmp_path):
    track = np.array([[1.5, 2.0], [np.nan, np.nan], [3.0, 4.25]])
    write_truth(tmp_path / "t.csv", track, first_frame=7)
    frames, pos = read_truth(tmp_path / "t.csv")
    assert frames.tolist() == [7, 9] and pos.tolist() == [[1.5, 2.0], [3.0, 4.25]]


@pytest.mark.parametrize("text, words", [
    ("", "first line"),
    ("t,y,x\n1,2,3\n", "first line"),
    ("frame,row,col\n", "lists no frame"),
    ("frame,row,col\n1,2\n", "expected 3 values"),
    ("frame,row,col\n1,a,3\n", "not numbers"),
    ("frame,row,col\n1.5,2,3\n", "not numbers"),
    ("frame,row,col\n-1,2,3\n", "frame must be >= 0"),
    ("frame,row,col\n1,nan,3\n", "finite"),
    ("frame,row,col\n3,2,3\n3,2,3\n", "increasing order"),
])
def test_bad_truth_files(tmp_path, text, words):
    with pytest.raises(InputError, match=words):
        read_truth(_write(tmp_path, text))


def test_missing_truth_file(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_truth(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="is a folder"):
        read_truth(tmp_path)


def test_box_and_euclidean_hits():
    # a peak 5 px down and 5 px right of the target: Euclidean 7.07, box 5
    out = np.zeros((2, 20, 20))
    out[:, 10, 10] = 1.0
    track = np.array([[5.0, 5.0], [5.0, 5.0]])
    assert distance([[10, 10]], [[5, 5]], "box").tolist() == [5.0]
    assert hit_rate(out, track, radius=6, warmup=0, norm="box") == 1.0
    assert hit_rate(out, track, radius=6, warmup=0, norm="euclidean") == 0.0
