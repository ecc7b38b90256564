"""GS vs GS+Ours-M on synthetic scenes, cold restart vs warm start (issue: +Ours experiments).

For each scene: one warm-start run and one cold-restart run of the +Ours loop. Iteration 0 of
both is plain GS with the same config and seed, so the cold run starts from a copy of the warm
run's iteration 0 (its fit.json keeps the steps and seconds it cost; ``--no-share-first`` fits
it again). Both are scored per iteration against the canonical ground truth and
with the paper's flow-warped metrics. Prints, per scene and on average, the canonical gain of
the loop and the GS steps and wall time each schedule needs to reach 90% of the cold-restart
gain (canonical LPIPS where its weights are present, else canonical PSNR).

    .venv/bin/python benchmarks/imc_experiment.py --scenes data/small/* --out runs/imc-small \\
        --iterations 5 --preset small [--steps 1500] [--warm-fraction 0.25] [--runs warm cold no-warp gated]

``--runs no-warp gated`` adds two warm-start variants: the same refits on the original images
(the control: what the extra steps alone do) and the loop with the flow gates on
(``imc_min_flow = 0.5`` px and ``imc_consistency``).

Records go to OUT/records (readable by `plantbench report OUT/records`). ``--table-only
RECORDS...`` prints the tables of existing records and runs nothing, e.g. of the committed ones:

    .venv/bin/python benchmarks/imc_experiment.py --table-only leaderboard/imc-small/records

The last column of the first table, warm minus control, is what the motion compensation itself
does (the control refits the same steps on the original images); it is averaged per wind level
(the scene name's last ``-`` part).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
from pathlib import Path

from plantbench.bench.records import read_records
from plantbench.bench.runner import EvalOptions, model_folder, run_eval, scene_key
from plantbench.data.layout import load_scene

WARM, COLD = "GS+Ours", "GS+Ours (cold)"
# warm-start variants (--runs no-warp gated): the same refits on the ORIGINAL images (every flow
# rejected, so any gain is the extra steps), and the loop with the flow gates on
CONTROL, GATED = "GS refit (no warp)", "GS+Ours (gated)"
CONTROLS = {CONTROL: {"imc_min_flow": 1e9}, GATED: {"imc_min_flow": 0.5, "imc_consistency": True}}
RUNS = {"warm": WARM, "cold": COLD, "no-warp": CONTROL, "gated": GATED}


def loop_dir(out: Path, label: str, scene_dir: str, seed: int = 0) -> Path:
    """The +Ours loop folder the eval harness gives (label, scene, seed)."""
    return model_folder(out, label, scene_key(load_scene(scene_dir)), seed) / "model"


def share_first_iteration(out: Path, scenes: list[str], label: str) -> None:
    """Copy each scene's finished warm iteration 0 into run ``label`` (where it has none yet)."""
    for d in scenes:
        src, dst = loop_dir(out, WARM, d) / "iter_0000", loop_dir(out, label, d) / "iter_0000"
        if (src / "fit.json").is_file() and not dst.exists():
            shutil.copytree(src, dst.with_name(dst.name + ".tmp"), dirs_exist_ok=True)
            dst.with_name(dst.name + ".tmp").rename(dst)


def curve(records: list[dict], key: str) -> list[tuple[int, float, int, float]]:
    """(iteration, value, fit steps, fit seconds) sorted by iteration."""
    out = []
    for r in records:
        v = r["splits"]["input"]["mean"].get(key)
        out.append((r["iteration"], v, r["fit"]["steps"] or 0, r["fit"]["seconds"] or 0.0))
    return sorted(out)


def cost_to_target(c: list[tuple[int, float, int, float]], target: float, higher_better: bool):
    """(iteration, cumulative steps, cumulative seconds) of the first iteration reaching target."""
    steps = secs = 0
    for it, v, s, t in c:
        steps += s
        secs += t
        if v is not None and (v >= target if higher_better else v <= target):
            return it, steps, secs
    return None


def fmt(t, useful: bool) -> str:
    if not useful:
        return "n/a (no gain)"
    return "not reached" if t is None else f"{t[0]} / {t[1]} / {t[2]:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+")
    ap.add_argument("--out")
    ap.add_argument("--table-only", nargs="+", metavar="RECORDS", type=Path,
                    help="print the tables of existing records (e.g. leaderboard/imc-small/records), run nothing")
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--preset", default="small")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--warm-fraction", type=float, default=0.25)
    ap.add_argument("--flow", default="dis-medium")
    ap.add_argument("--metrics", nargs="+", default=["psnr", "ssim", "lpips"])
    ap.add_argument("--no-share-first", action="store_true", help="fit iteration 0 of the cold run again")
    ap.add_argument("--runs", nargs="+", choices=list(RUNS), default=["warm", "cold"],
                    help="which runs (the table reads every record in OUT); warm runs first")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace records made with another config (finished iterations are re-scored, not refit)")
    args = ap.parse_args()
    if args.table_only:
        print_tables(read_records(args.table_only))
        return
    if not (args.scenes and args.out):
        ap.error("--scenes and --out are required unless --table-only is given")
    out = Path(args.out)
    opts = EvalOptions(metrics=tuple(args.metrics), flow=args.flow, steps=args.steps)
    base = {"preset": args.preset, "iterations": args.iterations, "imc_flow": args.flow}
    warm_cfg = {**base, "warm_start": True, "warm_fraction": args.warm_fraction}
    configs = {WARM: warm_cfg, COLD: {**base, "warm_start": False},
               **{label: {**warm_cfg, **extra} for label, extra in CONTROLS.items()}}
    summaries = []
    for label in [RUNS[r] for r in RUNS if r in args.runs]:
        config = configs[label]
        if label != WARM and not args.no_share_first:
            share_first_iteration(out, args.scenes, label)
        summaries.append(run_eval("gs+imc", args.scenes, out, config=config, label=label, options=opts,
                                  overwrite=args.overwrite))
    for s in summaries:
        for job, err in s.failed:
            print(f"FAILED {job.label} {job.scene_dir}: {err.splitlines()[0]}", file=sys.stderr)

    print_tables(read_records([out / "records"]))


def print_tables(records: list[dict]) -> None:
    """Per scene: canonical value of GS and of each run's last iteration, and the GS steps and
    seconds to 90 % of the cold-restart gain (where a cold run exists); then the cost table."""
    has_lpips = any(r["splits"]["input"]["mean"].get("lpips_canonical") is not None for r in records)
    key, higher = ("lpips_canonical", False) if has_lpips else ("psnr_canonical", True)
    by_scene: dict[str, dict[str, list[dict]]] = {}
    for r in records:
        by_scene.setdefault(r["scene"]["id"], {}).setdefault(r["label"], []).append(r)
    last_it = max((r["iteration"] for r in records if r["label"] == WARM), default=0)

    print(f"\nmetric: {key} ({'higher' if higher else 'lower'} is better); M = {last_it}\n")
    labels_seen = [label for label in (COLD, WARM, *CONTROLS) if any(label in labels for labels in by_scene.values())]
    print("| scene | GS | " + "".join(f"{label} M | " for label in labels_seen)
          + "cold: it / steps / s to 90% | warm: it / steps / s to 90% | warped PSNR GS -> warm M | warm - control |")
    print("|---" * (6 + len(labels_seen)) + "|")
    effect: dict[str, list[float]] = {}  # wind level (scene name suffix) -> warm minus control at M
    ratios_steps, ratios_time = [], []
    for sid, labels in sorted(by_scene.items()):
        w = curve(labels.get(WARM, []), key)
        if not w or w[0][1] is None:
            continue
        c = curve(labels.get(COLD, []), key)
        v0 = w[0][1]
        tc = tw = None
        useful = False
        if c:
            gain = c[-1][1] - v0
            useful = (gain > 0) if higher else (gain < 0)
            if useful:
                target = v0 + 0.9 * gain
                tc, tw = cost_to_target(c, target, higher), cost_to_target(w, target, higher)
        if tc and tw:
            ratios_steps.append(tw[1] / tc[1])
            ratios_time.append(tw[2] / tc[2])
        cells = "".join(f"{curve(labels[label], key)[-1][1]:.4f} | " if labels.get(label) else "- | "
                        for label in labels_seen)
        to90 = f"{fmt(tc, useful)} | {fmt(tw, useful)}" if c else "- (no cold run) | -"
        wp = curve(labels[WARM], "psnr_warped")
        delta = "-"
        if labels.get(CONTROL):
            d = w[-1][1] - curve(labels[CONTROL], key)[-1][1]
            effect.setdefault(sid.rsplit("-", 1)[-1], []).append(d)
            delta = f"{d:+.4f}"
        print(f"| {sid} | {v0:.4f} | {cells}{to90} | {wp[0][1]:.2f} -> {wp[-1][1]:.2f} | {delta} |")
    for level, ds in sorted(effect.items()):
        print(f"\nwarm - control at wind {level}: mean {statistics.mean(ds):+.4f}, min {min(ds):+.4f}, "
              f"max {max(ds):+.4f} ({len(ds)} scenes)", end="")
    print()
    if ratios_steps:
        print(f"\nwarm / cold to reach 90% of the cold gain: steps x{statistics.mean(ratios_steps):.2f}, "
              f"wall time x{statistics.mean(ratios_time):.2f} (mean over {len(ratios_steps)} scenes)")
    print_costs(by_scene, key)


def print_costs(by_scene: dict[str, dict[str, list[dict]]], key: str) -> None:
    """Per run and scene: change of ``key`` from iteration 0 to the last, and what it cost
    (GS steps and fit seconds summed over iterations, iteration 0 included)."""
    print(f"\n| run | scene | {key}: it 0 -> last (change) | novel-view psnr_canonical: it 0 -> last |"
          " GS steps | fit s |")
    print("|---|---|---|---|---|---|")
    for label in [WARM, COLD, *CONTROLS]:
        for sid, labels in sorted(by_scene.items()):
            recs = sorted(labels.get(label, []), key=lambda r: r["iteration"])
            if len(recs) < 2:
                continue
            a, b = (r["splits"]["input"]["mean"].get(key) for r in (recs[0], recs[-1]))
            na, nb = (r["splits"].get("novel", {}).get("mean", {}).get("psnr_canonical") for r in (recs[0], recs[-1]))
            nov = f"{na:.2f} -> {nb:.2f}" if na is not None and nb is not None else "-"
            steps = sum(r["fit"]["steps"] or 0 for r in recs)
            secs = sum(r["fit"]["seconds"] or 0.0 for r in recs)
            print(f"| {label} | {sid} | {a:.3f} -> {b:.3f} ({b - a:+.3f}) | {nov} | {steps} | {secs:.0f} |")


if __name__ == "__main__":
    main()
