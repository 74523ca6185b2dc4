"""emdfx score: a run's peaks against a truth track, the frame-difference baseline, --frames."""

import csv
import os

import numpy as np
import pytest

from emdfx import cli
from emdfx_base.truth import truth_track, write_truth
from studies import baseline, score
from testvectors import stimuli


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    folder = tmp_path_factory.mktemp("score")
    stim = stimuli.small_target(T=30, H=24, W=40, size=3, seed=2)
    np.save(folder / "clip.npy", stim.frames)
    track = stim.track.copy()
    track[[5, 17]] = np.nan                   # frames the truth does not list
    write_truth(folder / "track.csv", track)
    return folder, stim, track


def quiet(*args):
    return [*map(str, args), "--panels", "0", "--no-animation"]


def _run(folder, name, *extra):
    out = folder / name
    assert cli.main(quiet("run", "estmd", folder / "clip.npy", "--out", out, *extra)) == 0
    with np.load(out / "result.npz") as z:
        return out, z["peak"]


def test_score_of_a_run_with_a_frame_range(work, capsys):
    folder, stim, track = work
    out, peaks = _run(folder, "ranged", "--frames", "4:28", "--config", _config(folder, "subsample = 2"))
    capsys.readouterr()
    assert cli.main(["score", str(out), "--truth", str(folder / "track.csv")]) == 0
    text = capsys.readouterr().out
    # truth frame numbers are clip frames: frame t of the run is clip frame 4 + t
    want = score.score(peaks, truth_track(*_read(folder), 24, first_frame=4))
    lag, _ = score.track_lag(peaks, truth_track(*_read(folder), 24, first_frame=4), inlier=18.0)
    assert f"ESTMD output peak: hit rate {want['hit_rate']:.3f} ({want['hits']}/{want['scored']}" in text
    assert want["scored"] == 24 - 10 - 1                 # warm-up 10, clip frame 17 unlisted
    assert "clip frames 4..27, subsample 2" in text and "receptor block's centre" in text
    assert (f"lag {lag:+.2f} frames" in text) or np.isnan(lag)
    # the baseline on the same frames, on 2x2 blocks (the run's receptor spacing)
    b = score.score(baseline.frame_difference_peaks(stim.frames[4:28], 2), truth_track(*_read(folder), 24, first_frame=4))
    assert f"baseline |frame difference| on 2x2 blocks: hit rate {b['hit_rate']:.3f}" in text
    assert "verdict: the detector" in text
    files = sorted(os.listdir(out / "score"))
    assert files == ["distance.png", "score.csv", "score.txt"]
    with open(out / "score" / "score.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frame"]) for r in rows] == list(range(4, 28))
    assert sum(int(r["hit"]) for r in rows) == want["hits"]
    assert (out / "score" / "score.txt").read_text().splitlines() == text.splitlines()[:-1]


def test_options_radius_norm_input_and_npz_path(work, tmp_path, capsys):
    folder, stim, track = work
    out, peaks = _run(folder, "plain")
    moved = tmp_path / "moved.npy"
    np.save(moved, stim.frames)
    capsys.readouterr()
    assert cli.main(["score", str(out / "result.npz"), "--truth", str(folder / "track.csv"), "--radius", "2",
                     "--norm", "euclidean", "--warmup", "3", "--input", str(moved), "--out", str(tmp_path / "s")]) == 0
    text = capsys.readouterr().out
    want = score.score(peaks, truth_track(*_read(folder), 30), radius=2, norm="euclidean", warmup=3)
    assert f"hit rate {want['hit_rate']:.3f} ({want['hits']}/{want['scored']}" in text
    assert "within 2 px of the truth (Euclidean)" in text
    assert (tmp_path / "s" / "score.txt").is_file()
    assert cli.main(["score", str(out), "--truth", str(folder / "track.csv"), "--no-baseline"]) == 0
    assert "baseline" not in (out / "score" / "score.txt").read_text()


def test_run_truth_summary_matches_score(work, capsys):
    folder, stim, track = work
    out, peaks = _run(folder, "truthrun", "--frames", "2:30", "--truth", folder / "track.csv")
    want = score.score(peaks, truth_track(*_read(folder), 28, first_frame=2))
    summary = (out / "summary.txt").read_text()
    assert (f"truth: hit rate {want['hit_rate']:.3f} ({want['hits']} of {want['scored']} frames scored; "
            f"{want['no_peak']} without a peak); distance mean {want['mean_distance']:.2f} px, "
            f"median {want['median_distance']:.2f} px") in summary
    assert "frames >= 10 of the run (clip frames >= 12)" in summary


def test_pixel_emd_truth_scores_the_peak_of_d(work, capsys):
    folder, stim, track = work
    out = folder / "pix"
    assert cli.main(quiet("run", "pixel-emd", folder / "clip.npy", "--out", out, "--truth", folder / "track.csv")) == 0
    with np.load(out / "result.npz") as z:
        import golden
        d = golden.pixel_emd(stim.frames).d
        from emdfx_base.truth import peak_track
        np.testing.assert_array_equal(z["peak"], peak_track(d))
    assert "peak of d" in (out / "summary.txt").read_text()
    assert cli.main(["score", str(out), "--truth", str(folder / "track.csv")]) == 0
    assert "pixelEMD peak of d: hit rate" in capsys.readouterr().out


def _read(folder):
    from emdfx_base.truth import read_truth
    return read_truth(folder / "track.csv")


def _config(folder, line):
    path = folder / "cfg.toml"
    path.write_text(f'pipeline = "estmd"\n[params]\n{line}\n')
    return path
