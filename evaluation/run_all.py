"""Every thesis experiment (Ch. 5, 6) in one run, and the summary of thesis against vreelab.

Runs each experiment's evaluation script in turn, with a progress bar on stderr. Each writes
its figures (PNG) and tables (CSV) into ``OUT/<experiment>/`` (its printed output into
``OUT/<experiment>/output.txt``) and returns its summary rows. Then ``OUT/summary.csv`` and
``OUT/summary.md`` collect them: per result the thesis' section and value, vreelab's value, its
error against the simulator's truth (or the real data's reference), whether the data were
simulated or real, the bound it must stay within and the script and settings that produced
it. No number in the summary is typed in: each comes from the run (the thesis' from
``vreelab.experiments.thesis``).

``--only NAME ...`` runs some experiments and keeps the rows of the others from an earlier
summary in OUT made in the same mode (runs into one folder at the same time take turns to
write it).

An experiment that raises is reported and the others still run. The exit code is 0 when every
experiment ran and every bounded result lies within its bound, 1 otherwise (the failures are
listed on stderr), 2 for bad options.

``--rewrite`` runs nothing and rewrites ``summary.md`` (and the ``--readme`` block) from
``OUT/summary.csv``. ``--readme FILE`` replaces the block between :data:`README_START` and
:data:`README_END` in FILE with the summary's rows that stand beside a thesis result, linking
the figures (the repository's README shows the committed full-mode run this way).

Usage: ``python evaluation/run_all.py [--quick] [--out DIR] [--only NAME ...] [--rewrite]
[--readme FILE]``. ``--quick``
(or ``VREELAB_QUICK=1``) runs every experiment's short version, a few minutes in all; without
it the thesis' durations (60 s resting marker, 10 min of packets, 10 min of hand poses).
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib.util
import io
import os
import sys
import time
import traceback
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from vreelab.experiments.script import ScriptParser, prepare_out, write_table
from vreelab.experiments.summary import failed_rows, summary_markdown, summary_overview, summary_table
from vreelab.outputs import check_output, write_file
from vreelab.thesis import THESIS

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "results"

#: Folder name to script, in the order of the design's experiment table (thesis Ch. 5, 6).
EXPERIMENTS = {
    "calibration": "calibration",
    "accuracy": "accuracy",
    "jitter": "resting_jitter",
    "platform": "rotating_platform",
    "orientation": "orientation",
    "rate_latency": "rate_latency",
    "dead_zones": "dead_zones",
    "packet_loss": "packet_loss",
    "hand_pose": "hand_pose",
    "wand_calibration": "wand_calibration",
    "fusion": "fusion",
}

#: The design's experiment table, one thesis result per row: the summary must set each beside
#: vreelab's figure (the keys of ``vreelab.thesis.THESIS``).
DESIGN_ROWS = ("calibration_view_error", "rig_distance", "resting_jitter", "platform", "orientation_jitter",
               "position_rate", "frame_latency", "dead_zone", "packet_loss", "hand_latency")

README_START = "<!-- evaluation summary: written by evaluation/run_all.py --readme -->"
README_END = "<!-- end of the evaluation summary -->"


def load_script(name: str):
    """The evaluation script ``evaluation/<name>.py`` as a module (they are files, not a package)."""
    spec = importlib.util.spec_from_file_location(f"evaluation_{name}", HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_experiment(name: str, script: str, out: Path, quick: bool):
    """Run one script into ``out/name``; its report, or the exception's text."""
    folder = prepare_out(out / name)
    argv = ["--out", str(folder)] + (["--quick"] if quick else [])
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            report = load_script(script).main(argv)
        error = None
    except Exception:  # one experiment's failure must not stop the others
        report, error = None, traceback.format_exc()
    write_file(folder / "output.txt", printed.getvalue() + (error or ""), what="experiment log")
    return report, error


def readme_block(table, out: Path, document: Path) -> str:
    """The README's summary block: the rows beside a thesis result, with links to the figures."""
    folders = {f"evaluation/{script}.py": name for name, script in EXPERIMENTS.items()}
    figures = {}
    for experiment, script in table.groupby("experiment", sort=False)["script"].first().items():
        folder = out / folders.get(script, "")
        figures[experiment] = [Path(os.path.relpath(path, document.parent)).as_posix()
                               for path in sorted(folder.glob("*.png"))] if script in folders else []
    return f"{README_START}\n{summary_overview(table, figures)}\n{README_END}"


def replace_readme_block(document: Path, block: str | None) -> None:
    """Put ``block`` in place of the old one in ``document`` (which must hold the markers); with
    ``block`` None only check that it can."""
    text = document.read_text(encoding="utf-8")
    start, end = text.find(README_START), text.find(README_END)
    if start < 0 or end < start:
        raise ValueError(f"{document}: no block between {README_START!r} and {README_END!r}")
    if block is None:
        check_output(document, what="README")
        return
    write_file(document, text[:start] + block + text[end + len(README_END):], what="README")


def read_summary(path: Path):
    """A ``summary.csv`` read back as :func:`summary_table` made it (empty text stays empty)."""
    table = pd.read_csv(path, keep_default_na=False, dtype=str)
    for column in ("vreelab", "truth_error"):
        table[column] = pd.to_numeric(table[column], errors="coerce")
    table["ok"] = table["ok"].map({"True": True, "False": False, "": None})
    return table


def with_earlier_rows(table, path: Path, ran: set, quick: bool):
    """``table`` and the rows of ``path`` (an earlier summary) of the experiments not in ``ran``
    that ran in the same mode, in the order of :data:`EXPERIMENTS`."""
    if not path.exists():
        return table
    earlier = read_summary(path)
    if not set(table.columns) <= set(earlier.columns):
        return table
    order = {f"evaluation/{script}.py": i for i, script in enumerate(EXPERIMENTS.values())}
    same_mode = earlier["settings"].str.split().map(lambda words: "--quick" in words) == quick
    rerun = {f"evaluation/{EXPERIMENTS[name]}.py" for name in ran}
    kept = earlier[same_mode & ~earlier["script"].isin(rerun)]
    merged = pd.concat([kept[table.columns], table], ignore_index=True) if len(kept) else table
    return merged.sort_values("script", key=lambda column: column.map(order), kind="stable")


def main(argv=None) -> int:
    parser = ScriptParser(__doc__, out=DEFAULT_OUT)
    parser.add_argument("--only", nargs="+", choices=list(EXPERIMENTS), metavar="NAME",
                        help=f"run only these experiments (of: {', '.join(EXPERIMENTS)}); the summary "
                             "keeps the other experiments' rows of an earlier run in the same mode")
    parser.add_argument("--rewrite", action="store_true",
                        help="run nothing: rewrite summary.md (and --readme) from OUT/summary.csv")
    parser.add_argument("--readme", type=Path, metavar="FILE",
                        help="replace the summary block of this Markdown file (between the markers)")
    args = parser.parse_args(argv)
    if args.readme is not None:
        try:
            replace_readme_block(args.readme, None)
        except (OSError, ValueError) as exc:
            parser.error(str(exc))
    names = [] if args.rewrite else args.only or list(EXPERIMENTS)
    if args.rewrite and not (args.out / "summary.csv").exists():
        parser.error(f"--rewrite: no {args.out / 'summary.csv'} to rewrite from")
    out = prepare_out(args.out)
    reports, errors, seconds = {}, {}, {}
    with tqdm(names, desc="experiments", unit="experiment", file=sys.stderr) as bar:
        for name in bar:
            bar.set_postfix_str(name)
            start = time.perf_counter()
            report, error = run_experiment(name, EXPERIMENTS[name], out, args.quick)
            seconds[name] = time.perf_counter() - start
            if error is None:
                reports[f"evaluation/{EXPERIMENTS[name]}.py"] = report
            else:
                errors[name] = error
                tqdm.write(f"{name}: FAILED with an exception (see {out / name / 'output.txt'}):\n{error}",
                           file=sys.stderr)
    mode = "quick mode" if args.quick else "full mode"
    with open(out / ".summary.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # runs of other experiments into the same folder wait
        table = summary_table(reports)
        if args.only or args.rewrite:
            table = with_earlier_rows(table, out / "summary.csv", set(names), args.quick)
        write_table(table, out / "summary.csv")
        markdown = summary_markdown(table, title=f"vreelab against the thesis ({mode})")
        write_file(out / "summary.md", markdown, what="summary")
        if args.readme is not None:
            replace_readme_block(args.readme, readme_block(table, out, args.readme))
    print(markdown)
    print("seconds per experiment: " + ", ".join(f"{n} {s:.0f}" for n, s in seconds.items()))
    failed = failed_rows(table)
    for _, row in failed.iterrows():
        print(f"FAILED: {row['experiment']}: {row['quantity']} = {row['vreelab']:.4g} {row['unit']}, "
              f"outside {row['bound']} ({row['bound_reason']})", file=sys.stderr)
    for name in errors:
        print(f"FAILED: {name}: the experiment raised (see {out / name / 'output.txt'})", file=sys.stderr)
    missing = [] if args.only else sorted(set(DESIGN_ROWS) - set(table["thesis_key"]))
    for key in missing:
        print(f"FAILED: no result is set beside the thesis' {THESIS[key].section}: {THESIS[key].text}",
              file=sys.stderr)
    if len(failed) or errors or missing:
        print(f"run_all: {len(failed)} result(s) outside their bounds, {len(errors)} experiment(s) "
              f"failed, {len(missing)} thesis result(s) without a vreelab figure", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
