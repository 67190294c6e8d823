"""Benchmark: few-shot fine-tuning on real images, a learning curve (issue 13).

For each fold (one contiguous sequence of the venue trains, the other validates, and the
other way round) and each training-set size (``--sizes``, ``all`` = the whole sequence):
``gatepose dataset import`` (``--val``, ``--train-max``), then ``gatepose finetune``
into ``runs/bench/finetune/<fold>-<n>/``, and the val split scored by ``finetune``
itself (sigma 0.025, without and with crop refinement). The zero-shot row is the shipped
model on the same val split. Runs that finished are reused (``finetune`` resumes), so
an interrupted benchmark continues where it stopped.

Usage::

    .venv/bin/python bench/bench_finetune.py --src ../shared/data/real/washington-ob-race/corners.csv \
        [--folds 1 0] [--sizes 10 30 all] [--budget-min 30] [--threads 2]

Prints a Markdown table, writes ``runs/bench/finetune.json`` and, with ``--plot``, the
learning-curve figure (``docs/images/finetune-curve.png``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _zero_shot(data: Path, threads: int) -> dict:
    from gatepose.app.finetune import score_on_val
    from gatepose.runtime.metadata import CROP_MODEL, DETECTOR_MODEL, shipped_model

    return score_on_val(shipped_model(DETECTOR_MODEL), shipped_model(CROP_MODEL), data, threads)


def _run(src: Path, fold: str, size: str, args, work: Path) -> dict:
    from gatepose.dataset.imports import ImportConfig, import_dataset
    from gatepose.app.finetune import run_finetune
    from gatepose.train.finetune import load_finetune_config

    name = f"val{fold}-{size}"
    data = work / "data" / name
    if not (data / "data.yaml").is_file():
        cfg = ImportConfig(format="corners-csv", val=fold, train_max=None if size == "all" else int(size))
        import_dataset(src, data, cfg)
    t0 = time.time()
    res = run_finetune(data / "data.yaml", work / name,
                   load_finetune_config(args.config, budget_min=args.budget_min, threads=args.threads),
                   progress=False)
    return {"fold": fold, "size": size, "n_train": res.n_train_images, "n_val": res.n_val_images,
            "finetune_min": res.seconds / 60, "this_call_s": time.time() - t0, "val": res.val}


def _all(m: dict) -> str:
    """The median over every matched gate (score >= 0.01), when the run recorded it."""
    if "corner_median_all_px" not in m:  # runs scored before gatepose val reported it
        return ""
    return f"{m['corner_median_all_px']:.2f} ({m['n_matched_all']}/{m['n_gt']})"


def _table(rows: list[dict]) -> str:
    head = ("| val sequence | train images | refine | pose mAP50-95 @0.025 | pose mAP50-95 @0.25 | box mAP50 "
            "| corner median / p90 (px) | gates found | median, every matched gate (px) | fine-tune min |\n"
            "|---|---|---|---|---|---|---|---|---|---|")
    out = [head]
    for r in rows:
        for mode, m in r["val"].items():
            s25 = m.get("pose_map50_95_sigma0.25")
            out.append(f"| {r['val_name']} | {r['size_label']} | {mode} | {100 * m['pose_map50_95']:.1f} | "
                       f"{'' if s25 is None else f'{100 * s25:.1f}'} | {100 * m['box_map50']:.1f} | "
                       f"{m['corner_median_px']:.2f} / {m['corner_p90_px']:.2f} | {m['n_matched']}/{m['n_gt']} | "
                       f"{_all(m)} | {r.get('finetune_min', 0):.1f} |")
    return "\n".join(out)


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    val_name = {r["fold"]: r["val_name"] for r in rows}
    for fold in sorted(val_name):
        for mode, style in (("crop", "-o"), ("none", "--s")):
            pts = sorted((r["n_train"], 100 * r["val"][mode]["pose_map50_95"]) for r in rows if r["fold"] == fold)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=f"val {val_name[fold]}, refine {mode}")
    ax.set_xlabel("labelled training images (0 = shipped model)")
    ax.set_ylabel("pose mAP50-95 @ sigma 0.025")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _merge(args) -> int:
    docs = [json.loads(Path(p).read_text()) for p in args.merge]
    rows, seen = [], set()
    for d in docs:
        for r in d["rows"]:
            key = (r["fold"], r["size"])
            if key not in seen:
                seen.add(key)
                rows.append(r)
    rows.sort(key=lambda r: (r["fold"] != args.folds[0], r["n_train"]))
    machines = sorted({d["machine"] for d in docs})
    print(f"machine: {', '.join(machines)}\n\n{_table(rows)}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"machine": machines, "rows": rows}, indent=2, default=str))
    if args.plot:
        _plot(rows, Path(args.plot))
    return 0


def main(argv: list[str] | None = None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", default=None, help="labelled images (corners CSV)")
    ap.add_argument("--folds", nargs="+", default=["1", "0"], help="--val of each fold (sequence index)")
    ap.add_argument("--sizes", nargs="+", default=["10", "30", "all"])
    ap.add_argument("--budget-min", type=float, default=30.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--config", default=None, help="fine-tuning YAML")
    ap.add_argument("--work", default=str(ROOT / "runs" / "bench" / "finetune"))
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "finetune.json"))
    ap.add_argument("--plot", default=None, help="write the learning-curve PNG here")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="only merge the rows of earlier runs' JSON files into one table / plot")
    args = ap.parse_args(argv)
    if args.merge:
        return _merge(args)
    if args.src is None:
        ap.error("--src is required (unless --merge)")
    src, work = Path(args.src), Path(args.work)
    rows = []
    for fold in args.folds:
        zero = None
        for size in args.sizes:
            r = _run(src, fold, size, args, work)
            data = work / "data" / f"val{fold}-{size}" / "data.yaml"
            report = json.loads((data.parent / "import_report.json").read_text())
            r["val_name"] = ",".join(s["name"] for s in report.get("sequences", []) if s.get("split") == "val")
            r["size_label"] = str(r["n_train"])
            if zero is None:
                zero = {"fold": fold, "size": "0", "n_train": 0, "n_val": r["n_val"], "val_name": r["val_name"],
                        "size_label": "0 (shipped model)", "val": _zero_shot(data, args.threads)}
                rows.append(zero)
            rows.append(r)
            print(_table(rows[-1:]), flush=True)
    table = _table(rows)
    print(f"\nmachine: {machine_label()}\n\n{table}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": machine_label(), "budget_min": args.budget_min, "threads": args.threads,
                               "rows": rows}, indent=2, default=str))
    if args.plot:
        _plot(rows, Path(args.plot))
    return 0


if __name__ == "__main__":
    sys.exit(main())
