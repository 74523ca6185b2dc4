"""studies/tune.py on a synthetic small target with a known track: the search improves on the
defaults, the holdout is scored apart, the seed fixes the result whichever way the trials run,
and best.toml runs the best trial again."""

import dataclasses

import numpy as np
import pytest

import fixedpoint
import golden
from emdfx_base.errors import InputError
from studies import metrics, tune
from testvectors import stimuli

T, WARMUP, RADIUS = 30, 5, 3


@pytest.fixture(scope="module")
def target():
    # A 4x4 px target: larger than the defaults prefer (they hit 0.67 of the search frames).
    return stimuli.small_target(T=T, H=32, W=48, size=4, seed=1)


@pytest.fixture(scope="module")
def holdout():
    h = np.zeros(T, dtype=bool)
    h[22:] = True
    return h


def _tune(target, holdout, **kw):
    opts = dict(base=golden.ESTMDParams(fps=30.0), holdout=holdout, trials=12, seed=0, radius=RADIUS, norm="box",
                warmup=WARMUP)
    opts.update(kw)
    return tune.tune(target.frames, target.track, **opts)


@pytest.fixture(scope="module")
def result(target, holdout):
    return _tune(target, holdout)


def _plain(v):
    """Comparable with ==: arrays as lists, NaN as None."""
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if isinstance(v, float) and v != v:
        return None
    return v


def _strip(rows):
    """Trial rows without their timing."""
    return [{k: _plain(v) for k, v in r.items() if k != "seconds"} for r in rows]


def test_finds_a_config_at_least_as_good_as_the_default(result):
    best, default = result.rows[result.best], result.default
    assert default["phase"] == "default" and default["values"]["subsample"] == 1
    assert best["hit_rate"] >= default["hit_rate"]
    assert best["hit_rate"] > 0.75 > default["hit_rate"]      # 0.83 against 0.67 on this clip
    assert len(result.rows) == 12
    assert {r["phase"] for r in result.rows} == {"default", "random", "coordinate"}


def test_trial_scores_are_the_models_own(target, holdout, result):
    """The cached, block-averaged golden run scores what golden.estmd on the frames scores."""
    search = ~holdout
    for row in result.rows:
        if row["error"]:
            continue
        params = dataclasses.replace(result.base, **row["values"])
        out = golden.estmd(target.frames, params).output
        for mask, key in ((search, "hit_rate"), (holdout, "holdout_hit_rate")):
            track = np.where(mask[:, None], target.track, np.nan)
            want = metrics.hit_rate(out, track, radius=RADIUS, warmup=WARMUP, subsample=params.subsample, norm="box")
            assert row[key] == want, (row["index"], key)


def test_holdout_is_reported_apart(result, holdout):
    counts = {(r["scored"], r["holdout_scored"]) for r in result.rows if not r["error"]}
    assert counts == {(22 - WARMUP, T - 22)}
    assert any(r["holdout_hit_rate"] != r["hit_rate"] for r in result.rows)
    lines = tune.summary_lines(result)
    assert any("holdout" in line and f"on {T - 22} frames" in line for line in lines)


def test_holdout_frames_do_not_steer_the_search(target, holdout):
    """Changing the truth on the holdout frames changes no decision, only the holdout figures."""
    moved = target.track.copy()
    moved[holdout] += 100.0
    a = _tune(target, holdout)
    b = tune.tune(target.frames, moved, base=golden.ESTMDParams(fps=30.0), holdout=holdout, trials=12, seed=0,
                  radius=RADIUS, norm="box", warmup=WARMUP)
    assert [r["values"] for r in a.rows] == [r["values"] for r in b.rows]
    assert all(r["holdout_hit_rate"] == 0 for r in b.rows if not r["error"])


def test_same_seed_same_search_and_best_toml(tmp_path, target, holdout, result):
    again = _tune(target, holdout)
    assert _strip(again.rows) == _strip(result.rows)
    tune.write_report(result, tmp_path / "a")
    tune.write_report(again, tmp_path / "b")
    assert (tmp_path / "a" / "best.toml").read_text() == (tmp_path / "b" / "best.toml").read_text()
    other = _tune(target, holdout, seed=1)
    assert [r["values"] for r in other.rows[1:]] != [r["values"] for r in result.rows[1:]]


def test_best_toml_round_trip(tmp_path, target, result):
    before = _strip(result.rows)
    tune.write_report(result, tmp_path / "out", meta={"truth_track": target.track})
    assert _strip(result.rows) == before       # writing the report leaves the result as it was
    cfg = fixedpoint.ESTMDConfig.from_toml(tmp_path / "out" / "best.toml")
    assert cfg.params == result.params
    assert cfg == fixedpoint.ESTMDConfig.default(result.params)
    for name in ("trials.csv", "summary.txt", "report.md", "trials.png", "parameters.png", "distance.png"):
        assert (tmp_path / "out" / name).is_file()
    csv_lines = (tmp_path / "out" / "trials.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(result.rows) and csv_lines[0].startswith("index,phase,subsample,")


def test_jobs_2_equals_jobs_1(target, holdout, result):
    assert _strip(_tune(target, holdout, jobs=2).rows) == _strip(result.rows)


def test_dask_loopback_cluster_equals_serial(target, holdout, result):
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, processes=False, threads_per_worker=2, dashboard_address=None,
                      host="127.0.0.1", protocol="tcp") as cluster:
        rows = _tune(target, holdout, scheduler=cluster.scheduler_address).rows
        assert _strip(rows) == _strip(result.rows)
        with Client(cluster, set_as_default=False) as client:
            rows = _tune(target, holdout, scheduler=client, trials=4).rows
        assert _strip(rows) == _strip(_tune(target, holdout, trials=4).rows)


def test_fixed_model_trials(target, holdout):
    r = _tune(target, holdout, model="fixed", trials=3)
    params = dataclasses.replace(r.base, **r.rows[1]["values"])
    out = fixedpoint.estmd(target.frames, fixedpoint.ESTMDConfig.default(params)).to_float().output
    track = np.where(~holdout[:, None], target.track, np.nan)
    assert r.rows[1]["hit_rate"] == metrics.hit_rate(out, track, radius=RADIUS, warmup=WARMUP,
                                                     subsample=params.subsample, norm="box")


def test_search_space_is_data():
    assert "li_scale" in tune.SPACE          # searched once ESTMDParams has it
    space = tune.search_space(golden.ESTMDParams, {"subsample": (1, 2), "no_such_parameter": (1, 2)})
    assert space == {"subsample": (1, 2)}
    fields = {f.name for f in dataclasses.fields(golden.ESTMDParams)}
    assert set(tune.search_space()) == set(tune.SPACE) & fields


def test_budget_progress_and_convergence(target, holdout):
    lines = []
    r = _tune(target, holdout, trials=1, progress=lines.append)
    assert len(r.rows) == 1 and r.best == 0 and len(lines) == 1 and lines[0].startswith("trial 1/1 default")
    small = {"tau_slow": (70.0, 280.0)}
    r = _tune(target, holdout, trials=50, space=small)
    assert r.converged and len(r.rows) == 2     # base, then the one other value; nothing left to try


def test_no_search_frame_is_refused(target):
    with pytest.raises(InputError, match="no truth frame left"):
        tune.tune(target.frames, target.track, holdout=np.ones(T, dtype=bool), trials=2)
