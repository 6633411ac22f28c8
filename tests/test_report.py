"""The benchmark report: the papers' scoring (conditioning apart, episodes from 1) and rliable's statistics."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks.report import load_runs, load_tidy, method_pairs, summarise
from benchmarks.report import main as report_main
from benchmarks.stages import DONE, RUN, STAGE
from dcmrl_agent import stats

ENV = "DCMRLMaze-target-v0"


def _fake_trial(out: Path, method: str, task: int, seed: int, successes: list[int], conditioning: int = 0, meta_key: str = "") -> None:
    """A finished trial folder as the runner leaves it; ``conditioning`` first episodes are marked (adapt's schema)."""
    folder = out / "trial" / method / ENV / f"task{task}-seed{seed}-x"
    (folder / RUN).mkdir(parents=True)
    base = "dcmrl" if meta_key else "sac"
    config = {"kind": "trial", "method": base, "name": method, "env": ENV, "task": task, "seed": seed, "domain": "maze",
              "inputs": [meta_key] if meta_key else []}
    (folder / STAGE).write_text(json.dumps(config))
    (folder / DONE).write_text("{}")
    with (folder / RUN / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "env_steps", "return", "success", *(["conditioning"] if meta_key else [])])
        for k, s in enumerate(successes):  # adapt and the baselines count episodes from 0
            w.writerow([k, 100 * (k + 1), float(s), s, *([int(k < conditioning)] if meta_key else [])])


def _fake_meta(out: Path, method: str, seed: int, key: str) -> None:
    folder = out / "meta" / f"{method}-seed{seed}-{key}"
    folder.mkdir(parents=True)
    (folder / STAGE).write_text(json.dumps({"kind": "meta", "method": method, "seed": seed}))


def _summary(path: Path) -> dict[tuple[str, str, str], dict[str, str]]:
    return {(r["method"], r["metric"], r["versus"]): r for r in csv.DictReader(path.read_text().splitlines())}


# ---------------------------------------------------------------------------------------------- scoring
def test_window_scores_leave_the_conditioning_episodes_out():
    score = [1, 1, 1, 0, 0, 1]
    cond = [1, 1, 1, 0, 0, 0]
    np.testing.assert_allclose(stats.window_scores(score, cond, window=3), [np.nan, np.nan, np.nan, 0, 0, 1 / 3])
    np.testing.assert_allclose(stats.window_scores(score, None, window=2), [1, 1, 1, 0.5, 0, 0.5])
    assert stats.score_at(score, cond, 4, window=3) == 0.0  # episodes 2-4: only episode 4 counts
    assert np.isnan(stats.score_at(score, cond, 3, window=3))  # only conditioning episodes in the window
    assert np.isnan(stats.score_at(score, cond, 7))  # beyond the run
    assert stats.conditioning_score(score, cond) == 1.0 and np.isnan(stats.conditioning_score(score, [0] * 6))
    assert stats.first_finetuning_episode(cond) == 4 and stats.first_finetuning_episode([0, 0]) == 1


def test_report_scores_hand_made_episodes_csvs(tmp_path):
    # "meta": 20 conditioning episodes, all successes, then 30 fine-tuning episodes: task 0 always, task 1 never
    # "slow": 35 conditioning episodes, so the window of episode 30 (21-30) holds no fine-tuning episode
    # "base": a baseline (no conditioning column) that succeeds only in its 30th episode (row 29 of its CSV)
    _fake_meta(tmp_path, "dcmrl", 7, "abc123")
    for task in range(2):
        for seed in range(2):
            _fake_trial(tmp_path, "meta", task, seed, [1] * 20 + [int(task == 0)] * 30, conditioning=20, meta_key="abc123")
            _fake_trial(tmp_path, "slow", task, seed, [1] * 35 + [0] * 15, conditioning=35, meta_key="abc123")
            _fake_trial(tmp_path, "base", task, seed, [0] * 29 + [1] + [0] * 20)
    runs = load_runs(tmp_path)
    assert {r["method"]: r["episode"][0] for r in runs} == {"meta": 1, "slow": 1, "base": 1}  # numbered from 1
    rows = {r["method"]: r for r in summarise(runs, window=10, reps=200)}
    assert rows["meta"]["conditioning"] == (1.0, 1.0, 1.0)  # conditioning episodes scored on their own
    assert rows["meta"]["ep30"][0] == 0.5 and rows["meta"]["ep50"][0] == 0.5  # and left out of the episode scores
    assert rows["meta"]["ep30"][1:] == (0.5, 0.5)  # within each task the runs agree: a stratified interval has no width
    assert rows["slow"]["ep30"] is None and rows["slow"]["ep50"][0] == 0.0  # no fine-tuning episode in 21-30: empty
    assert rows["base"]["conditioning"] is None and rows["base"]["ep30"][0] == pytest.approx(0.1)  # episodes 21-30
    assert rows["base"]["final"][0] == 0.0  # episodes 41-50
    assert "ep100" not in rows["meta"]  # beyond the 50-episode budget: not a column

    assert report_main([str(tmp_path), "--reps", "200"]) == 0
    summary = _summary(tmp_path / "summary.csv")
    assert list(csv.reader((tmp_path / "summary.csv").read_text().splitlines()))[0] == ["method", "env", "metric", "mean", "ci_low", "ci_high", "runs", "versus"]
    assert float(summary["meta", "conditioning", ""]["mean"]) == 1.0 and summary["meta", "conditioning", ""]["runs"] == "4"
    assert float(summary["meta", "ep30", ""]["mean"]) == 0.5
    assert ("slow", "ep30", "") not in summary and ("base", "conditioning", "") not in summary  # empty: omitted
    assert {m for (m, metric, _) in summary if metric == "iqm_final"} == {"meta", "slow", "base"}
    poi = {(m, v): r for (m, metric, v), r in summary.items() if metric == "prob_improvement_final"}
    assert set(poi) == {("meta", "slow"), ("meta", "base"), ("slow", "base")}
    assert float(poi["meta", "base"]["mean"]) == 0.75  # task 0: 1 vs 0 always; task 1: 0 vs 0, a tie
    assert ("meta", "prob_improvement_ep50", "base") in summary and ("meta", "prob_improvement_ep30", "base") in summary

    tidy = list(csv.DictReader((tmp_path / "results_tidy.csv").read_text().splitlines()))
    first = next(r for r in tidy if r["method"] == "meta")
    assert first["episode"] == "1" and first["conditioning"] == "1" and first["meta_seed"] == "7"
    assert {r["meta_seed"] for r in tidy if r["method"] == "base"} == {""}
    table = (tmp_path / "results.md").read_text()
    assert "| conditioning | ep 30 | ep 50 | final |" in table and "ep 100" not in table
    assert "| DCMRLMaze-target-v0 | meta | 4 | 1.00 [1.00, 1.00] | 0.50 [0.50, 0.50] |" in table
    # P(X > Y) at the final window, at episode 30 (the first window after 20 conditioning episodes) and at 50
    assert "| DCMRLMaze-target-v0 | meta | base | 0.75 [0.75, 0.75] | 0.50 [0.50, 0.50] | 0.75 [0.75, 0.75] | meta better |" in table
    for name in ("curves.png", "curves.svg", "profiles.png", "improvement.png"):
        assert (tmp_path / name).stat().st_size > 1000

    # the same report again from the tidy file alone (without the run folders' meta-training levels)
    again = tmp_path / "again"
    assert report_main(["--from-tidy", str(tmp_path / "results_tidy.csv"), "--out", str(again), "--reps", "200"]) == 0
    for name in ("summary.csv", "results_tidy.csv"):
        assert (again / name).read_text() == (tmp_path / name).read_text()
    split = "Per meta-training seed"
    assert (again / "results.md").read_text().split(split)[0] == table.split(split)[0]


def test_per_meta_seed_rows_beside_each_meta_trainings_end_level(tmp_path):
    # meta seed 0 solves task 0 and 1 after conditioning, seed 1 neither; seed 0's meta-training ended higher
    for seed, key, success, train in ((0, "k0", 1, [0.1] * 5 + [0.5] * 10), (1, "k1", 0, [0.1] * 15)):
        _fake_meta(tmp_path, "dcmrl", seed, key)
        progress = tmp_path / "meta" / f"dcmrl-seed{seed}-{key}" / RUN
        progress.mkdir()
        with (progress / "progress.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["epoch", "train_success", "posterior_success", "prior_success"])
            for epoch, value in enumerate(train, 1):
                w.writerow([epoch, value, value, 0.0])
        for task in range(2):
            _fake_trial(tmp_path, "dcmrl", task, seed, [0] * 20 + [success] * 30, conditioning=20, meta_key=key)
    _fake_trial(tmp_path, "sac", 0, 0, [0] * 50)
    assert report_main([str(tmp_path), "--reps", "200"]) == 0
    table = (tmp_path / "results.md").read_text().split("Per meta-training seed")[1]
    assert "| DCMRLMaze-target-v0 | dcmrl | 0 | 2 | 0.00 [0.00, 0.00] | 1.00 [1.00, 1.00] | 1.00 [1.00, 1.00] | 1.00 [1.00, 1.00] | 15 | 0.50 / 0.50 / 0.00 |" in table
    assert "| DCMRLMaze-target-v0 | dcmrl | 1 | 2 | 0.00 [0.00, 0.00] | 0.00 [0.00, 0.00] | 0.00 [0.00, 0.00] | 0.00 [0.00, 0.00] | 15 | 0.10 / 0.10 / 0.00 |" in table
    assert "| sac |" not in table  # no meta-training: no per-seed row
    # the end levels in summary.csv: the mean over the two meta seeds, with an interval over them
    summary = _summary(tmp_path / "summary.csv")
    post, prior = summary["dcmrl", "train_posterior", ""], summary["dcmrl", "train_prior", ""]
    assert float(post["mean"]) == pytest.approx(0.3) and post["runs"] == "2"
    assert float(post["ci_low"]) == pytest.approx(0.1) and float(post["ci_high"]) == pytest.approx(0.5)
    assert float(prior["mean"]) == 0.0 and ("sac", "train_posterior", "") not in summary
    assert (tmp_path / "meta_training.png").exists()


def test_an_older_tidy_file_counts_from_0_and_takes_meta_seeds_from_the_suite(tmp_path):
    path = tmp_path / "results_tidy.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "base_method", "env", "task", "seed", "episode", "env_steps", "return", "success", "score", "conditioning"])
        for k in range(3):
            w.writerow(["dcmrl", "dcmrl", ENV, 0, 1, k, 10 * k, 0.0, 0, 0.0, int(k == 0)])
            w.writerow(["sac", "sac", ENV, 0, 1, k, 10 * k, 1.0, 1, 1.0, 0])
    from benchmarks.suite import load_suite

    runs = {r["method"]: r for r in load_tidy(path, load_suite("maze-quick"))}  # meta_seed: 0 for every trial
    assert runs["dcmrl"]["episode"].tolist() == [1, 2, 3] and runs["dcmrl"]["conditioning"].tolist() == [1, 0, 0]
    assert runs["dcmrl"]["meta_seed"] == 0 and runs["sac"]["meta_seed"] is None
    assert load_tidy(path)[0]["meta_seed"] is None  # no suite, no column: unknown


def test_method_pairs_put_the_more_elaborate_method_first():
    base = {m: m for m in ("sac", "spirl", "simpl", "dcmrl")} | {"dcmrl-vq": "dcmrl"}
    pairs = method_pairs(["sac", "spirl", "simpl", "dcmrl", "dcmrl-vq"], base)
    assert ("dcmrl", "simpl") in pairs and ("simpl", "spirl") in pairs and ("dcmrl", "spirl") in pairs and ("spirl", "sac") in pairs
    assert ("dcmrl", "dcmrl-vq") in pairs and len(pairs) == 10


# ---------------------------------------------------------------------------------------------- rliable
MATRIX = np.array([[0.1, 0.5, 0.9], [0.3, 0.4, 1.0], [0.0, 0.8, 0.7], [0.2, 0.6, 0.95]])  # 4 runs x 3 tasks
OTHER = np.array([[0.0, 0.5, 0.6], [0.1, 0.3, 0.8], [0.2, 0.2, 0.9]])  # 3 runs x 3 tasks


def test_wrappers_give_rliables_own_numbers():
    from rliable import library as rly
    from rliable import metrics

    funcs = {"mean": metrics.aggregate_mean, "median": metrics.aggregate_median, "iqm": metrics.aggregate_iqm}
    ours = stats.aggregate_estimates(MATRIX, reps=500, seed=3)
    np.random.seed(3)  # rliable's bootstrap draws from NumPy's global generator
    point, interval = rly.get_interval_estimates({"a": MATRIX}, lambda x: np.array([f(x) for f in funcs.values()]), reps=500)
    for k, name in enumerate(funcs):
        assert ours[name] == (pytest.approx(point["a"][k]), pytest.approx(interval["a"][0, k]), pytest.approx(interval["a"][1, k]))
    assert ours["iqm"][0] == pytest.approx(stats.iqm(MATRIX.ravel()))

    p, low, high = stats.probability_of_improvement(MATRIX, OTHER, reps=300, seed=4)
    np.random.seed(4)
    point, interval = rly.get_interval_estimates({"a": [MATRIX, OTHER]}, lambda x, y: np.array([metrics.probability_of_improvement(x, y)]), reps=300)
    assert (p, low, high) == (pytest.approx(point["a"][0]), pytest.approx(interval["a"][0, 0]), pytest.approx(interval["a"][1, 0]))

    taus = np.linspace(0, 1, 11)
    profiles, cis = stats.performance_profiles({"a": MATRIX}, taus, reps=200, seed=5)
    np.random.seed(5)
    direct, direct_cis = rly.create_performance_profile({"a": MATRIX}, taus, reps=200)
    np.testing.assert_allclose(profiles["a"], direct["a"])
    np.testing.assert_allclose(cis["a"], direct_cis["a"])

    curves = np.stack([MATRIX, MATRIX[::-1] * 0.5], axis=-1)  # runs x tasks x 2 episodes
    mean, low, high = stats.curve_estimates(curves, reps=200, seed=6)
    np.random.seed(6)
    point, interval = rly.get_interval_estimates({"a": curves}, lambda x: np.mean(x, axis=(0, 1)), reps=200)
    np.testing.assert_allclose(mean, point["a"])
    np.testing.assert_allclose(np.stack([low, high]), interval["a"])


def test_bootstraps_are_seeded_and_leave_numpys_generator_alone():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = stats.aggregate_estimates(MATRIX, reps=300, seed=0)
    assert np.array_equal(np.random.get_state()[1], before)
    assert stats.aggregate_estimates(MATRIX, reps=300, seed=0) == a
    assert stats.aggregate_estimates(MATRIX, reps=300, seed=1) != a


def test_interval_widths_on_known_cases():
    constant = np.full((5, 3), 0.4)
    assert stats.aggregate_estimates(constant, reps=200) == {a: (pytest.approx(0.4),) * 3 for a in stats.AGGREGATES}
    # 100 runs of one task, half successes: the mean's 95% interval is about 0.5 +- 1.96 * 0.05
    coin = np.array([[0.0], [1.0]] * 50)
    _, low, high = stats.aggregate_estimates(coin, ("mean",), reps=4000)["mean"]
    assert low == pytest.approx(0.402, abs=0.015) and high == pytest.approx(0.598, abs=0.015)
    _, low90, high90 = stats.aggregate_estimates(coin, ("mean",), confidence=0.90, reps=4000)["mean"]
    assert low < low90 < 0.5 < high90 < high  # a 90% interval is not a 95% one: narrower, inside it
    assert high90 - low90 == pytest.approx(2 * 1.645 * 0.05, abs=0.02)
    # stratified: tasks differ, runs within a task agree -> no uncertainty left; pooled runs -> some
    strata = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    assert stats.aggregate_estimates(strata, ("mean",), reps=300)["mean"] == (0.5, 0.5, 0.5)
    m = stats.score_matrix([0, 0, 0, 1, 1, 1], [0, 0, 0, 1, 1, 1])
    _, low, high = stats.aggregate_estimates(m.pooled(), ("mean",), reps=300)["mean"]
    assert low < 0.5 < high
    # probability of improvement: dominance is 1 with no width, identical runs are a tie
    assert stats.probability_of_improvement(MATRIX + 2, MATRIX, reps=200) == (1.0, 1.0, 1.0)
    assert stats.probability_of_improvement(MATRIX, MATRIX, reps=200)[0] == 0.5
    assert stats.probability_of_improvement(OTHER, MATRIX, reps=200)[0] == pytest.approx(
        1 - stats.probability_of_improvement(MATRIX, OTHER, reps=200)[0])


def test_score_matrix_groups_runs_by_task_and_pools_unequal_counts():
    m = stats.score_matrix([1, 0, 1, 0], [0.1, 0.2, 0.3, float("nan")])
    assert not m.stratified and m.values.shape == (3, 1) and "task 0: 1, task 1: 2" in m.note
    m = stats.score_matrix([1, 0, 1, 0], [0.1, 0.2, 0.3, 0.4])
    assert m.stratified and m.tasks == (0, 1) and m.values.tolist() == [[0.2, 0.1], [0.4, 0.3]]
    assert stats.score_matrix([0, 1], [float("nan")] * 2) is None
    x, y = stats.aligned(m, stats.score_matrix([0], [0.5]))
    assert x.values.shape == (4, 1) and y.values.shape == (1, 1) and "pooled" in x.note


def test_one_run_per_task_is_pooled_for_intervals_and_makes_no_claim(tmp_path):
    m = stats.score_matrix([0, 1, 2], [0.0, 0.5, 1.0])
    assert not m.stratified and m.values.shape == (3, 1) and m.note == stats.SINGLE_NOTE
    _, low, high = stats.aggregate_estimates(m, ("mean",), reps=300)["mean"]
    assert low < 0.5 < high  # the interval is over tasks, not a zero-width stratified one
    point, low, high = stats.aggregate_estimates(np.array([[0.7]]), ("mean",))["mean"]
    assert point == 0.7 and np.isnan(low) and np.isnan(high)  # one run: no interval
    one = stats.score_matrix([0, 1, 2], [1.0, 1.0, 0.0], pool_single=False)
    assert one.stratified and one.values.shape == (1, 3)
    p, low, high = stats.probability_of_improvement(one.values, np.zeros((1, 3)))
    assert p == pytest.approx(5 / 6) and np.isnan(low) and np.isnan(high)

    for task in range(3):  # one seed per task, as in kitchen-quick
        _fake_trial(tmp_path, "meta", task, 0, [0] * 5 + [1] * 15, conditioning=5, meta_key="k")
        _fake_trial(tmp_path, "base", task, 0, [0] * 20)
    assert report_main([str(tmp_path), "--reps", "200"]) == 0
    table = (tmp_path / "results.md").read_text()
    assert "| DCMRLMaze-target-v0 | meta | base | 1.00 | no interval (one run per task): no claim |" in table
    assert stats.SINGLE_NOTE in table
    summary = _summary(tmp_path / "summary.csv")
    assert summary["meta", "prob_improvement_final", "base"]["ci_low"] == ""


def test_median_is_rliables_median_of_task_means_and_of_runs_when_pooled():
    m = stats.score_matrix([0, 0, 1, 1, 2, 2], [0.0, 1.0, 0.2, 0.2, 0.9, 0.9])  # task means 0.5, 0.2, 0.9
    assert stats.aggregate_estimates(m, ("median",), reps=100)["median"][0] == pytest.approx(0.5)
    pooled = stats.score_matrix([0, 1, 2], [0.0, 0.1, 0.9])  # one run per task: pooled
    assert stats.aggregate_estimates(pooled, ("median", "mean"), reps=100) == {
        "median": (pytest.approx(0.1), pytest.approx(0.0), pytest.approx(0.9)), "mean": (pytest.approx(1 / 3), pytest.approx(0.0), pytest.approx(0.9))}


def test_seeds_run_in_two_sessions_report_together_and_a_run_twice_is_refused(tmp_path, capsys):
    """Evidence that accumulates: a session's runs plus an earlier report's results_tidy.csv (other
    seeds), or several tidy files, make one report; a trial present in two sources is refused."""
    first, second = tmp_path / "session1", tmp_path / "session2"
    for task in range(2):
        _fake_trial(first, "base", task, 0, [1, 0] * 10)
        _fake_trial(second, "base", task, 1, [0] * 20)
    assert report_main([str(first), "--reps", "100"]) == 0
    assert report_main([str(second), "--reps", "100", "--with-tidy", str(first / "results_tidy.csv")]) == 0
    both = _summary(second / "summary.csv")
    assert both["base", "final", ""]["runs"] == "4" and float(both["base", "final", ""]["mean"]) == 0.25
    merged = tmp_path / "merged"
    assert report_main(["--from-tidy", str(first / "results_tidy.csv"), str(tmp_path / "s2.csv"), "--out", str(merged)]) == 2
    (tmp_path / "s2.csv").write_text((second / "results_tidy.csv").read_text())
    assert report_main(["--from-tidy", str(first / "results_tidy.csv"), str(tmp_path / "s2.csv"), "--out", str(merged), "--reps", "100"]) == 2
    assert "is in both" in capsys.readouterr().err  # second's tidy already holds first's runs
    assert report_main([str(first), "--reps", "100", "--with-tidy", str(first / "results_tidy.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "run base/DCMRLMaze-target-v0/task0-seed0 is in both" in err[0]


def _fake_meta_progress(out: Path, seed: int, key: str, posterior: float) -> None:
    """A meta stage that logged 10 epochs at ``posterior`` success (prior mode 0.25)."""
    _fake_meta(out, "dcmrl", seed, key)
    progress = out / "meta" / f"dcmrl-seed{seed}-{key}" / RUN
    progress.mkdir()
    with (progress / "progress.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["epoch", "train_success", "posterior_success", "prior_success", "diag/probe_accuracy"])
        for epoch in range(1, 11):
            w.writerow([epoch, posterior, posterior, 0.25, 0.5])


def test_meta_training_levels_travel_with_the_tidy_file_into_a_later_sessions_report(tmp_path, capsys):
    """A session's run folders may be gone when the next one reports: the report's meta_progress.csv keeps
    each meta-training's curves, so the merged report still has every seed's end level."""
    first, second = tmp_path / "session1", tmp_path / "session2"
    for out, seed, key, posterior in ((first, 0, "k0", 0.75), (second, 1, "k1", 0.25)):
        _fake_meta_progress(out, seed, key, posterior)
        for task in range(2):
            _fake_trial(out, "dcmrl", task, seed, [0] * 20 + [1] * 30, conditioning=20, meta_key=key)
    report = tmp_path / "report1"
    assert report_main([str(first), "--out", str(report), "--reps", "100"]) == 0
    assert {r["meta_key"] for r in csv.DictReader((report / "meta_progress.csv").open())} == {"k0"}
    # the run folder of session 1 is gone; session 2 reports its own seed with session 1's committed report
    import shutil

    shutil.rmtree(first)
    assert report_main([str(second), "--reps", "100", "--with-tidy", str(report / "results_tidy.csv")]) == 0
    post = _summary(second / "summary.csv")["dcmrl", "train_posterior", ""]
    assert post["runs"] == "2" and float(post["mean"]) == pytest.approx(0.5)
    table = (second / "results.md").read_text().split("Per meta-training seed")[1]
    assert "| dcmrl | 0 | 2 |" in table and "| 10 | 0.75 / 0.75 / 0.25 |" in table  # seed 0's level, from the CSV
    assert {r["meta_key"] for r in csv.DictReader((second / "meta_progress.csv").open())} == {"k0", "k1"}
    assert (second / "meta_training.png").exists()
    # --from-tidy alone keeps them too
    rebuilt = tmp_path / "rebuilt"
    assert report_main(["--from-tidy", str(second / "results_tidy.csv"), "--out", str(rebuilt), "--reps", "100"]) == 0
    assert _summary(rebuilt / "summary.csv")["dcmrl", "train_posterior", ""]["runs"] == "2"
    # one meta-training in two sources (its trials renamed away, so only the meta stage collides) is refused
    clash = tmp_path / "clash"
    _fake_meta_progress(clash, 0, "other", 0.5)
    _fake_trial(clash, "sac", 0, 0, [0] * 20)
    capsys.readouterr()
    assert report_main([str(clash), "--reps", "100", "--with-tidy", str(report / "results_tidy.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the meta-training dcmrl, seed 0 is in both" in err[0]


def test_a_tidy_source_gives_only_the_methods_named_after_its_colon_renamed_as_asked(tmp_path, capsys):
    """`--with-tidy CSV:dcmrl-e300=dcmrl` takes another suite's runs of the same stage under this suite's name,
    with their meta-training levels; the methods it does not name stay out."""
    study, here = tmp_path / "study", tmp_path / "here"
    _fake_meta_progress(study, 0, "k0", 0.75)
    for task in range(2):
        _fake_trial(study, "dcmrl", task, 0, [0] * 20 + [1] * 30, conditioning=20, meta_key="k0")
        _fake_trial(study, "sac", task, 0, [0] * 50)
        _fake_trial(here, "spirl", task, 0, [1] * 50)
    assert report_main([str(study), "--reps", "100"]) == 0
    rows = list(csv.DictReader((study / "results_tidy.csv").open()))
    for r in rows:
        r["method"] = "dcmrl-e300" if r["method"] == "dcmrl" else r["method"]
    with (study / "results_tidy.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    progress = (study / "meta_progress.csv").read_text().replace(",dcmrl,dcmrl,", ",dcmrl-e300,dcmrl,")
    (study / "meta_progress.csv").write_text(progress)
    assert report_main([str(here), "--reps", "100", "--with-tidy", f"{study / 'results_tidy.csv'}:dcmrl-e300=dcmrl"]) == 0
    summary = _summary(here / "summary.csv")
    assert {m for m, _, _ in summary} == {"dcmrl", "spirl"}  # sac not taken, dcmrl-e300 renamed
    assert summary["dcmrl", "train_posterior", ""]["mean"] == "0.75"
    capsys.readouterr()
    assert report_main([str(here), "--with-tidy", f"{study / 'results_tidy.csv'}:dcmrl"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no method dcmrl (it has dcmrl-e300, sac)" in err[0]


def test_summary_csv_keeps_full_precision_so_the_docs_tables_round_as_results_md(tmp_path: Path) -> None:
    # 20 runs whose mean is 0.5049999... in floating point: results.md prints it 0.50; a summary.csv
    # that wrote it to 6 digits (0.505) made the docs' tables print 0.51 beside it
    from benchmarks.report.files import write_summary
    from benchmarks.report.tables import _cell, fmt, read_summary

    point = float(np.mean([0.05] * 6 + [0.7] * 14))
    assert f"{point:.2f}" == "0.50"
    rows = [{"method": "m", "env": "E", "counts": {"ep30": 20}, "ep30": (point, 0.42, 0.59)}]
    write_summary(rows, [], tmp_path / "summary.csv")
    (row,) = read_summary(tmp_path / "summary.csv")
    assert float(row["mean"]) == point
    assert fmt(_cell(row)) == f"{point:.2f} [0.42, 0.59]"
