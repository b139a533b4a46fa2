"""Side-by-side table of evaluated runs, as the paper's Tables I and IV, in Markdown, plus a bar chart.

Examples:
  python tools/compare.py runs/transfer_cube/*
  python tools/compare.py runs/insertion/* --out results/insertion
  python tools/compare.py runs/transfer_cube/bikc_plus/20261214-160000 runs/transfer_cube/cp/20261214-161000

Each path is a run folder (with results.json) or a method folder (its latest evaluated run is used, or
the runs whose names match --run-name, a shell-style pattern); evaluations made with tools/eval.py
(``<run>/evals/<time>``) are added with --evals. When several runs of one method were trained with
different seeds, a row "<method> (mean of N seeds)" gives the mean ± std over the seeds (with --evals, also
over the evaluations of one label, e.g. a variant, made on runs of different seeds):
  python tools/compare.py runs/transfer_cube/* --run-name 'sweep_s*'
With --against METHOD, a second table gives each other method's overall success minus METHOD's, pairing
each variant with the same variant of METHOD (e.g. "bikc_plus, temporal ensembling" with "cp, temporal
ensembling") on the same seed set:
  python tools/compare.py runs/insertion/bikc_plus runs/insertion/cp --run-name 'servo_s*' --evals --against cp
"""

from __future__ import annotations

import argparse
import fnmatch
import sys
from pathlib import Path

from bikc.cli.common import console_script

ORDER = ["act", "dp", "cp", "bikc", "bikc_plus"]  # the paper's row order; others follow by name


def run_seed(run: Path, res: dict) -> int | None:
    """The training seed of a run: from its results, else from its saved config."""
    if res.get("seed") is not None:
        return int(res["seed"])
    try:
        import yaml

        return int(yaml.safe_load((run / "config.yaml").read_text()).get("seed"))
    except (OSError, TypeError, ValueError, AttributeError):
        return None


def with_seed_means(rows: list[dict]) -> list[dict]:
    """After the runs of each method trained with several distinct seeds, a row with their mean ± std.
    Runs evaluated on different seed sets (tuning, evaluation) are never averaged together."""
    from bikc.results import seed_mean

    out: list[dict] = []
    groups: dict[tuple[str, str | None], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["method"], r["results"].get("seed_set")), []).append(r)
    for (method, _), group in groups.items():
        out += group
        runs = [r for r in group if r.get("seed") is not None]
        if len(runs) >= 2 and len({r["seed"] for r in runs}) == len(runs):
            out.append(seed_mean(runs, f"{method} (mean of {len(runs)} seeds)"))
    return out


def repeated_evaluations(rows: list[dict]) -> list[list[dict]]:
    """Groups of two or more evaluations of one run under one label and seed set, in the rows' order: each would count
    as a training seed of its own in the means, the per-seed differences and the pooled intervals."""
    seen: dict[tuple, list[dict]] = {}
    for r in rows:
        res = r["results"]
        key = (str(Path(r["owner"]).resolve()), r["method"], res.get("seed_set"),
               tuple(sorted(e.get("seed") for e in res.get("episodes") or [])))
        seen.setdefault(key, []).append(r)
    return [group for group in seen.values() if len(group) > 1]


def count_once(rows: list[dict]) -> list[dict]:
    """The rows with every repeated evaluation (``repeated_evaluations``) counted once: the earliest written of each
    group stays (then the first by folder), the others are left out of every table, with a warning on stderr that
    names the folders."""

    def written(r: dict) -> tuple[float, str]:
        try:
            return (Path(r["run"]) / "results.json").stat().st_mtime, str(r["run"])
        except OSError:
            return float("inf"), str(r["run"])

    dropped: set[int] = set()
    for group in repeated_evaluations(rows):
        kept, *extra = sorted(group, key=written)
        dropped.update(id(r) for r in extra)
        print(f"warning: {' and '.join(str(r['run']) for r in group)} evaluate the same run under one label on the same "
              f"seeds; counted once ({kept['run']}), the others are left out of the tables: remove the extra folders or "
              "give them another --label", file=sys.stderr)
    return [r for r in rows if id(r) not in dropped]


def find_runs(paths: list[Path], with_evals: bool, run_name: str | None = None) -> list[dict]:
    from bikc.errors import BikcError
    from bikc.pipeline import read_stamps
    from bikc.results import read_results

    rows = []
    for path in paths:
        if path.is_file():
            continue  # a shell glob like runs/transfer_cube/* also matches earlier comparison files
        if not path.is_dir():
            raise BikcError(f"{path} does not exist (give run folders or method folders, e.g. runs/transfer_cube/*)")
        if (path / "results.json").is_file() or (path / "config.yaml").is_file():
            candidates = [path]
        elif run_name is not None:
            candidates = sorted(p for p in path.iterdir() if p.is_dir() and fnmatch.fnmatch(p.name, run_name))
        else:  # the most recently evaluated run of this method
            done = [p for p in path.iterdir() if p.is_dir() and (p / "results.json").is_file()]
            candidates = sorted(done, key=lambda p: (p / "results.json").stat().st_mtime, reverse=True)[:1]
        for run in candidates:
            res = read_results(run)
            base = (res or {}).get("method", run.parent.name)  # an evaluation's label starts with its run's method
            if res is not None:
                stamps = read_stamps(run)
                wall = sum(v.get("seconds", 0.0) for k, v in stamps.items() if k != "report") / 60.0 if stamps else None
                rows.append({"method": base, "results": res, "wall_minutes": wall, "run": run,
                             "seed": run_seed(run, res), "base": base, "owner": run})
            if with_evals and (run / "evals").is_dir():
                for ev in sorted((run / "evals").iterdir()):
                    res = read_results(ev)
                    if res is not None:
                        rows.append({"method": res.get("method", run.parent.name), "results": res,
                                     "wall_minutes": None, "run": ev, "seed": run_seed(run, res), "base": base,
                                     "owner": run})
    if not rows:
        raise BikcError(f"no evaluated runs (results.json) under {', '.join(map(str, paths))}")
    return sorted(rows, key=lambda r: (ORDER.index(r["method"]) if r["method"] in ORDER else len(ORDER), r["method"]))


def main() -> int:
    p = argparse.ArgumentParser(prog="compare.py", description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", type=Path, help="run folders or method folders")
    p.add_argument("--out", type=Path, help="output stem (default <common parent>/comparison): writes .md and .png")
    p.add_argument("--evals", action="store_true", help="also list evaluations made with tools/eval.py")
    p.add_argument("--run-name", help="in method folders, use the runs whose names match this pattern (default: the latest evaluated)")
    p.add_argument("--against", metavar="METHOD",
                   help="also tabulate every other method's overall success minus this method's (e.g. cp), per variant and "
                        "seed set, with per-seed differences and a 95%% interval")
    args = p.parse_args()
    import os

    from bikc.files import atomic_write_text
    from bikc.results import TABLE_NOTE, bar_chart, difference_table, markdown_table, modes_table

    rows = count_once(find_runs(args.paths, args.evals, args.run_name))
    by_task: dict[str, list[dict]] = {}
    for r in rows:
        by_task.setdefault(r["results"]["task"], []).append(r)
    parent = Path(os.path.commonpath([str(p.resolve()) for p in args.paths if p.is_dir()]))
    if (parent / "results.json").is_file() or (parent / "config.yaml").is_file():
        parent = parent.parent
    stem = args.out or (parent / "comparison")
    stem.parent.mkdir(parents=True, exist_ok=True)
    text = ""
    for task, task_rows in by_task.items():
        task_rows = with_seed_means(task_rows)
        text += f"## {task}\n\n" + markdown_table(task_rows) + "\n"
        if args.against:
            diff = difference_table(task_rows, args.against)
            text += (f"Overall success minus {args.against}'s:\n\n" + diff + "\n" if diff else
                     f"(no runs of {args.against} to compare with on {task})\n\n")
        modes = modes_table(task_rows)
        if modes:  # a multi-modal task: the behaviour modes the rollouts took (the paper's Table III)
            text += "Behaviour modes (the first gripper to touch the object):\n\n" + modes + "\n"
        png = bar_chart(task_rows, stem.with_name(f"{stem.name}_{task}.png"), title=f"{task}: success per stage")
        text += f"![{task}]({png.name})\n\n"
        text += "Runs: " + ", ".join(f"`{r['run']}`" for r in task_rows if "run" in r) + "\n\n"
    text += TABLE_NOTE
    md = atomic_write_text(stem.with_suffix(".md"), text)
    print(text, end="")
    print(f"\nwrote {md} and {', '.join(str(stem.with_name(f'{stem.name}_{t}.png')) for t in by_task)}")
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
