"""Results in the paper's convention: cumulative stage rates, the Wilson interval, means over training
seeds in tools/compare.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bikc.envs.metrics import EpisodeStages, summarize
from bikc.results import (
    aggregate,
    difference_interval,
    markdown_table,
    paired_difference_interval,
    seed_mean,
    wilson_interval,
)

REPO = Path(__file__).resolve().parents[1]
STAGES = ["grasp", "lift", "transfer"]


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 50)
    assert lo == 0.0 and hi == pytest.approx(0.0713, abs=1e-4)
    lo, hi = wilson_interval(50, 50)
    assert lo == pytest.approx(0.9287, abs=1e-4) and hi == pytest.approx(1.0)
    lo, hi = wilson_interval(25, 50)
    assert lo == pytest.approx(0.3664, abs=1e-4) and hi == pytest.approx(0.6336, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def block(reached: list[list[bool]]) -> dict:
    return summarize(STAGES, [EpisodeStages(r, [0 if x else -1 for x in r]) for r in reached])


def test_aggregate_reports_cumulative_rates_first():
    # 4 rollouts: all grasp, 2 lift, 1 transfers -> cumulative 1, .5, .25; conditional 1, .5, .5
    b = block([[True, True, True], [True, True, False], [True, False, False], [True, False, False]])
    a = aggregate([b], STAGES)
    assert {s: a["stages"][s]["mean"] for s in STAGES} == {"grasp": 1.0, "lift": 0.5, "transfer": 0.25}
    assert {s: a["conditional"][s]["mean"] for s in STAGES} == {"grasp": 1.0, "lift": 0.5, "transfer": 0.5}
    assert a["successes"] == 1 and a["overall"]["mean"] == 0.25
    assert a["overall_ci95"] == pytest.approx(list(wilson_interval(1, 4)))
    table = markdown_table([{"method": "m", "results": {"stages": STAGES, "aggregate": a}}])
    assert "| m | 100.0 | 50.0 | 25.0 | 25.0 | 5–70 |" in table


def fake_run(root: Path, method: str, name: str, seed: int, transfers: int, n: int = 10, seed_set: str = "evaluation") -> Path:
    run = root / "transfer_cube" / method / name
    run.mkdir(parents=True)
    b = block([[True, True, i < transfers] for i in range(n)])
    res = {"task": "transfer_cube", "stages": STAGES, "method": method, "seed": seed, "aggregate": aggregate([b], STAGES),
           "blocks": [b], "episodes": [], "seed_set": seed_set}
    (run / "results.json").write_text(json.dumps(res))
    return run


def fake_eval(run: Path, label: str, transfers: int, n: int = 10) -> None:
    """A tools/eval.py evaluation of `run` labelled `label` (the run's results with other outcomes)."""
    ev = run / "evals" / label.replace(", ", "_")
    ev.mkdir(parents=True)
    res = json.loads((run / "results.json").read_text())
    b = block([[True, True, i < transfers] for i in range(n)])
    res.update({"method": label, "aggregate": aggregate([b], STAGES), "blocks": [b]})
    (ev / "results.json").write_text(json.dumps(res))


def test_seed_mean_row(tmp_path):
    rows = [{"method": "cp", "results": json.loads(fake_run(tmp_path, "cp", f"s{s}", s, t).joinpath("results.json").read_text()),
             "seed": s} for s, t in ((0, 4), (1, 8))]
    row = seed_mean(rows, "cp (mean of 2 seeds)")
    a = row["results"]["aggregate"]
    assert a["overall"]["mean"] == pytest.approx(0.6) and a["overall"]["std"] == pytest.approx(0.2)
    assert a["successes"] == 12 and a["rollouts"] == 20
    assert a["overall_ci95"] == pytest.approx(list(wilson_interval(12, 20)))


def test_compare_adds_a_mean_over_training_seeds(tmp_path):
    for seed, t in ((0, 5), (1, 7), (2, 9)):
        fake_run(tmp_path, "bikc_plus", f"sweep_s{seed}", seed, t)
    fake_run(tmp_path, "cp", "sweep_s0", 0, 3)
    fake_run(tmp_path, "cp", "other", 5, 0)
    out = subprocess.run([sys.executable, str(REPO / "tools" / "compare.py"), *map(str, (tmp_path / "transfer_cube").iterdir()),
                          "--run-name", "sweep_s*", "--out", str(tmp_path / "cmp")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "| bikc_plus (mean of 3 seeds) | 100.0 | 100.0 | 70.0 ± 16.3 | 70.0 ± 16.3 |" in out.stdout
    assert "cp (mean" not in out.stdout  # one matching cp run: no mean row
    assert (tmp_path / "cmp_transfer_cube.png").is_file()


def test_compare_evals_get_a_mean_over_training_seeds_per_label(tmp_path):
    """--evals: the evaluations of one label (a variant) made on runs of different seeds get their own mean row;
    two labels are never averaged together."""
    for seed, t, tv in ((0, 5, 2), (1, 7, 4), (2, 9, 9)):
        run = fake_run(tmp_path, "bikc_plus", f"sweep_s{seed}", seed, t)
        for label, hits in (("bikc_plus, variant", tv), ("bikc_plus, other", 10 - tv)):
            fake_eval(run, label, hits)
    out = subprocess.run([sys.executable, str(REPO / "tools" / "compare.py"), str(tmp_path / "transfer_cube" / "bikc_plus"),
                          "--run-name", "sweep_s*", "--evals", "--out", str(tmp_path / "cmp")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "| bikc_plus (mean of 3 seeds) | 100.0 | 100.0 | 70.0 ± 16.3 |" in out.stdout
    assert "| bikc_plus, variant (mean of 3 seeds) | 100.0 | 100.0 | 50.0 ± 29.4 |" in out.stdout
    assert "| bikc_plus, other (mean of 3 seeds) | 100.0 | 100.0 | 50.0 ± 29.4 |" in out.stdout
    assert out.stdout.count("(mean of 3 seeds)") == 3


def test_compare_never_averages_tuning_and_evaluation_seed_results(tmp_path):
    fake_run(tmp_path, "cp", "e_s0", 0, 4)
    fake_run(tmp_path, "cp", "e_s1", 1, 6)
    fake_run(tmp_path, "cp", "t_s2", 2, 10, seed_set="tuning")
    out = subprocess.run([sys.executable, str(REPO / "tools" / "compare.py"), *map(str, (tmp_path / "transfer_cube" / "cp").iterdir()),
                          "--out", str(tmp_path / "cmp")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "| cp (mean of 2 seeds) | 100.0 | 100.0 | 50.0 ± 10.0 |" in out.stdout  # the two evaluation-seed runs only
    assert "| cp [tuning seeds] | 100.0 | 100.0 | 100.0 |" in out.stdout and "mean of 3" not in out.stdout


def test_difference_interval_known_values():
    # Newcombe (1998), Stat. Med. 17:873, example (a): 56/70 - 48/80, hybrid score interval 0.0524 to 0.3339
    lo, hi = difference_interval(56, 70, 48, 80)
    assert lo == pytest.approx(0.0524, abs=1e-4) and hi == pytest.approx(0.3339, abs=1e-4)
    lo, hi = difference_interval(10, 10, 0, 10)  # stays inside [-1, 1] at the extremes
    assert 0.0 < lo < hi <= 1.0


def scenes(successes: list[bool], first: int = 1000) -> dict:
    """A results.json's episodes: one rollout per environment seed first, first + 1, ..."""
    return {"episodes": [{"seed": first + i, "success": ok} for i, ok in enumerate(successes)]}


def test_paired_difference_interval_pairs_rollouts_by_scene():
    # 4 scenes, d_k = 0, 1, 0, 0: the bootstrap mean is Binomial(4, 1/4) / 4, whose 2.5 and 97.5 percentiles are 0 and 0.75
    lo, hi = paired_difference_interval([scenes([True, True, False, False])], [scenes([True, False, False, False])])
    assert (lo, hi) == (0.0, 0.75)
    same = [scenes([True, False] * 5)]
    assert paired_difference_interval(same, same) == (0.0, 0.0)
    # two methods failing the same hard scenes: 40/50 against 35/50, the extra failures in 5 scenes of the same 15. Pooled
    # rollouts (Newcombe) cannot tell this from chance; paired by scene the difference is clear
    a, b = scenes([i >= 10 for i in range(50)]), scenes([i >= 15 for i in range(50)])
    lo, hi = paired_difference_interval([a, a], [b, b])
    assert difference_interval(80, 100, 70, 100)[0] < 0 < lo < 0.1 < hi
    # several training seeds of each method: the mean of each method's per-scene share
    lo, hi = paired_difference_interval([scenes([True] * 4), scenes([False] * 4)], [scenes([False] * 4)])
    assert lo == hi == 0.5
    # no pairing without the same scenes in every run, or without per-rollout records
    assert paired_difference_interval([scenes([True] * 4)], [scenes([True] * 4, first=2000)]) is None
    assert paired_difference_interval([scenes([True] * 4)], [scenes([True] * 3)]) is None
    assert paired_difference_interval([{"episodes": []}], [scenes([True])]) is None


def test_compare_against_pairs_methods_and_variants(tmp_path):
    """--against cp: BiKC+ minus CP per seed, their mean and spread and Newcombe's interval; a variant is paired
    only with the same variant of CP, and a variant CP lacks gets no row."""
    for seed, bp, cp, bv, cv in ((0, 7, 5, 3, 6), (1, 9, 5, 3, 6)):
        for method, hits, vhits in (("bikc_plus", bp, bv), ("cp", cp, cv)):
            run = fake_run(tmp_path, method, f"sweep_s{seed}", seed, hits)
            for label, n in ((f"{method}, variant", vhits), (f"{method}, only mine", 1)):
                if not (method == "cp" and label.endswith("only mine")):
                    fake_eval(run, label, n)
    root = tmp_path / "transfer_cube"
    out = subprocess.run([sys.executable, str(REPO / "tools" / "compare.py"), str(root / "bikc_plus"), str(root / "cp"),
                          "--run-name", "sweep_s*", "--evals", "--against", "cp", "--out", str(tmp_path / "cmp")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lo, hi = difference_interval(16, 20, 10, 20)
    # these runs keep no per-rollout records, so nothing can be paired by environment seed: the last column says so
    assert f"| bikc_plus − cp | 2 / 2 | +20.0/+40.0 | +30.0 | 10.0 | {100 * lo:+.1f} to {100 * hi:+.1f} | – |" in out.stdout
    lo, hi = difference_interval(6, 20, 12, 20)
    assert f"| bikc_plus − cp, variant | 2 / 2 | -30.0/-30.0 | -30.0 | 0.0 | {100 * lo:+.1f} to {100 * hi:+.1f} |" in out.stdout
    assert "only mine |" not in out.stdout.split("minus cp's")[1]  # CP has no such variant: nothing to subtract
    assert (tmp_path / "cmp.md").read_text().count("| bikc_plus − cp") == 2
    # a method that is not in the table is said so, not an empty table
    out = subprocess.run([sys.executable, str(REPO / "tools" / "compare.py"), str(root / "bikc_plus"), "--run-name", "sweep_s*",
                          "--against", "act", "--out", str(tmp_path / "cmp2")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "(no runs of act to compare with on transfer_cube)" in out.stdout


def test_eps_curve_keeps_the_seed_sets_apart(tmp_path):
    """benchmarks/eps_curve.py plots the evaluations that differ from the run only in eps, on one seed set: the
    tuning points never mix with the evaluation points, and another override keeps an evaluation off the curve."""
    import yaml

    run = tmp_path / "run"
    base = {"eps": 0.06, "seed_set": "evaluation", "episodes": 10, "workers": 2, "videos": 0, "repredict": "never"}
    (run / "evals").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump({"method": "bikc_plus", "evaluate": base}))

    def result(path: Path, hits: int, n: int = 10, **ev) -> None:
        b = block([[True, True, i < hits] for i in range(n)])
        path.mkdir(parents=True, exist_ok=True)
        (path / "results.json").write_text(json.dumps({"task": "transfer_cube", "stages": STAGES, "aggregate": aggregate([b], STAGES),
                                                       "evaluate": {**base, **ev}, "seed_set": ev.get("seed_set", "evaluation"),
                                                       "sampling": {}}))

    result(run, 6)
    result(run / "evals" / "e1", 9, eps=0.1)
    result(run / "evals" / "rep", 1, eps=0.2, repredict="chunk")  # not an eps-only change
    result(run / "evals" / "t06", 5, n=20, eps=0.06, seed_set="tuning", episodes=20)
    result(run / "evals" / "t1", 15, n=20, eps=0.1, seed_set="tuning", episodes=20)
    script = REPO / "benchmarks" / "eps_curve.py"
    out = subprocess.run([sys.executable, str(script), str(run)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "| 0.06 | 100 | 100 | 60 |" in out.stdout and "| 0.1 | 100 | 100 | 90 |" in out.stdout and "| 0.2 |" not in out.stdout
    assert (run / "report" / "eps_curve.png").is_file()
    out = subprocess.run([sys.executable, str(script), str(run), "--seed-set", "tuning"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "| 0.06 | 100 | 100 | 25 |" in out.stdout and "| 0.1 | 100 | 100 | 75 |" in out.stdout
    assert (run / "report" / "eps_curve_tuning.png").is_file()


def test_compare_counts_one_run_evaluated_twice_under_one_label_once(tmp_path):
    """Two evaluations of one run with the same label on the same seeds would each count as a training seed in the
    seed means and the pooled intervals: compare.py names both folders, keeps the first and leaves the copy out of
    the tables; distinct labels pass without a word."""
    import shutil

    run = fake_run(tmp_path, "cp", "s0", 0, 5)
    fake_eval(run, "cp, variant", 6)
    fake_eval(run, "cp, other", 7)
    cmd = [sys.executable, str(REPO / "tools" / "compare.py"), str(run), "--evals", "--out", str(tmp_path / "cmp")]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "warning" not in out.stderr
    first = out.stdout
    shutil.copytree(run / "evals" / "cp_variant", run / "evals" / "again")
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    warning = [line for line in out.stderr.splitlines() if line.startswith("warning:")]
    assert len(warning) == 1 and str(run / "evals" / "cp_variant") in warning[0] and str(run / "evals" / "again") in warning[0]
    assert "counted once" in warning[0]
    assert out.stdout.count("| cp, variant |") == 1 and "mean of 2 seeds" not in out.stdout
    listed = next(line for line in out.stdout.splitlines() if line.startswith("Runs:"))
    assert (str(run / "evals" / "again") in listed) != (str(run / "evals" / "cp_variant") in listed)  # one listed
    assert out.stdout.replace("/again`", "/cp_variant`") == first
