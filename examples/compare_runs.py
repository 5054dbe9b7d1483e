"""Compare two runs: heading and cross-track error on one figure, and one metric by hand.

    auvlog sil examples/two-waypoints.toml --out runs/a
    auvlog sil examples/two-waypoints.toml --out runs/b --fault loss=0.02,seed=1
    python examples/compare_runs.py runs/a runs/b --out compare.png

Loads each run folder with the DataFrame API (``auvlog.read_run``: one DataFrame per
topic, indexed by sim time ``t_sim_s``), plots the true heading (unwrapped, deg) and the
controller's cross-track error (m) of both runs, and computes the RMS cross-track error
over the mission by hand (rows until the guidance mode is DONE), printed next to auvlog's
own ``xte_rms_m`` (truth cross-track error; docs/metrics.md) as a check.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display needed
import matplotlib.pyplot as plt
import numpy as np

from auvlog import read_run
from auvlog.replay.metrics import compute

DONE = 4  # auvlog.channels.MODE_VALUES["DONE"]


def xte_rms_by_hand(guidance) -> float:
    """RMS of the logged cross-track error (m) while the mission runs (mode != DONE)."""
    flying = guidance[guidance["mode"] != DONE]
    return math.sqrt(float(np.mean(flying["xte_m"].to_numpy() ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs=2, type=Path, metavar="RUN")
    ap.add_argument("--out", type=Path, default=Path("compare.png"))
    args = ap.parse_args()

    fig, (ax_psi, ax_xte) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for run_dir in args.runs:
        run = read_run(run_dir, topics=["/plant/state", "/controller/guidance"])
        state, guidance = run["/plant/state"], run["/controller/guidance"]
        ax_psi.plot(state.index, np.degrees(np.unwrap(state["psi_rad"])), label=run_dir.name)
        ax_xte.plot(guidance.index, guidance["xte_m"], label=run_dir.name)
        auvlog_value = compute(run_dir).values["xte_rms_m"]
        print(f"{run_dir}: xte RMS by hand {xte_rms_by_hand(guidance):.4f} m, "
              f"auvlog xte_rms_m {auvlog_value:.4f} m")
    ax_psi.set_ylabel("heading psi [deg]")
    ax_xte.set_ylabel("cross-track error [m]")
    ax_xte.set_xlabel("sim time [s]")
    for ax in (ax_psi, ax_xte):
        ax.grid(True)
        ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
