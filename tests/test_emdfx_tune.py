"""emdfx tune estmd: the files it writes, progress lines, --holdout, and best.toml run again by
emdfx run (same hit rate on the search frames as the best trial)."""

import re

import numpy as np
import pytest

from emdfx import cli
from emdfx_base.truth import read_truth, truth_track, write_truth
from studies import score
from testvectors import stimuli


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune")
    stim = stimuli.small_target(T=34, H=32, W=48, size=4, seed=1)
    np.save(folder / "clip.npy", stim.frames)
    track = stim.track.copy()
    track[30:] = np.nan                         # the truth ends at clip frame 29: frames 30.. are never read
    write_truth(folder / "track.csv", track)
    return folder


def test_tune_writes_a_usable_best_toml(work, capsys):
    out = work / "t"
    args = ["tune", "estmd", str(work / "clip.npy"), "--truth", str(work / "track.csv"), "--out", str(out),
            "--trials", "8", "--seed", "3", "--holdout", "22:30", "--warmup", "5", "--radius", "3"]
    assert cli.main(args) == 0
    cap = capsys.readouterr()
    trial_lines = [ln for ln in cap.err.splitlines() if ln.startswith("trial ")]
    assert len(trial_lines) == 8 and trial_lines[0].startswith("trial 1/8 default: (base): hit rate")
    assert "clip frames 0..29" in cap.err          # up to the last truth frame
    for name in ("best.toml", "trials.csv", "summary.txt", "report.md", "trials.png", "parameters.png",
                 "distance.png"):
        assert (out / name).is_file(), name
    summary = (out / "summary.txt").read_text()
    m = re.search(r"best \(trial \d+\): hit rate ([0-9.]+) on (\d+) search frames, holdout ([0-9.]+) on (\d+) frames",
                  summary)
    assert m and int(m[2]) == 22 - 5 and int(m[4]) == 30 - 22
    assert "receptor block centre in input pixels" in summary and "6 px" not in summary
    # emdfx run with best.toml: the same hit rates on the same frames
    run = work / "r"
    assert cli.main(["run", "estmd", str(work / "clip.npy"), "--out", str(run), "--config", str(out / "best.toml"),
                     "--panels", "0", "--no-animation"]) == 0
    with np.load(run / "result.npz") as z:
        peaks = z["peak"][:30]
    truth = truth_track(*read_truth(work / "track.csv"), 30)
    hold = np.arange(30) >= 22
    for mask, got in ((~hold, m[1]), (hold, m[3])):
        s = score.score(peaks, truth, radius=3, warmup=5, select=mask)
        assert f"{s['hit_rate']:.3f}" == got


def test_same_seed_same_best_toml(work, capsys):
    texts = []
    for name in ("a", "b"):
        assert cli.main(["tune", "estmd", str(work / "clip.npy"), "--truth", str(work / "track.csv"), "--out",
                         str(work / name), "--trials", "5", "--no-progress"]) == 0
        texts.append((work / name / "best.toml").read_text())
    assert texts[0] == texts[1]
    assert "trial " not in capsys.readouterr().err      # --no-progress
