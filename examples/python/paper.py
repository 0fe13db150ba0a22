"""Qiu & Yang (2013), Figs. 3 and 13, from Python through the drillsim package.

    pip install ./python            # once (matplotlib optional: pip install matplotlib)
    python examples/python/paper.py [--samples 100] [--duration 80] [--out paper-figures]

Fig. 3: bit and top speed of the paper case (ω_d = 15 rad/s, r_h = 0.6): the bit sticks and
slips while the top turns at about 15 rad/s. The script prints the window metrics and the
stick-slip verdict (exit status 1 if the run does not show the paper's stick-slip).

Fig. 13: standard deviation of the bit speed over 100 Monte Carlo samples under random bit
torque of intensity S₀ = 200 (N·m)²·s at ω_d = 30 rad/s; the paper reads it "fluctuating around
0.14 rad/s". Fewer samples (--samples 16) or a shorter run (--duration 20) give a quicker look.

With matplotlib installed both figures are written to --out as PNG; without it the script prints
the numbers only.
"""

import argparse
import sys
from pathlib import Path

import drillsim


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=100, help="Monte Carlo samples (paper: 100)")
    ap.add_argument("--duration", type=float, default=None, help="Monte Carlo run length [s] (paper: 80)")
    ap.add_argument("--threads", type=int, default=None, help="worker threads (default: all cores)")
    ap.add_argument("--out", type=Path, default=Path("paper-figures"), help="folder for the figures")
    ap.add_argument("--progress", action="store_true", help="show progress bars")
    args = ap.parse_args()

    # Fig. 3: the deterministic paper case.
    case = drillsim.Case.builtin()  # examples/qiu-yang-2013/stick-slip-15.toml
    r = drillsim.run(case, progress=args.progress or None)
    w = r.summary["windows"][0]
    print(f"Fig. 3 ({case.name}): window {w['t0']:g}–{w['t1']:g} s")
    print(
        f"  bit speed {w['bit_speed']['min']:.2f}…{w['bit_speed']['max']:.2f} rad/s "
        f"(mean {w['bit_speed']['mean']:.2f}), SSI {w['ssi']:.3f}, "
        f"period {w['period_s']:.2f} s ({w['cycles']:.1f} cycles)"
    )
    verdict = "STICK-SLIP" if w["stick_slip"] else "no stick-slip"
    print(f"  verdict: {verdict} (the paper: stick-slip at 15 rad/s)")

    # Fig. 13: Monte Carlo at 30 rad/s, S₀ = 200.
    mc_case = drillsim.Case.builtin("mc-s0-200")  # examples/qiu-yang-2013/mc-s0-200.toml
    m = drillsim.mc(
        mc_case,
        samples=args.samples,
        duration=args.duration,
        threads=args.threads,
        progress=args.progress or None,
    )
    mw = m.summary["windows"][0]
    print(
        f"Fig. 13 ({mc_case.name}, {m.summary['samples']} samples, seed {m.summary['seed']}): "
        f"σ of bit speed {mw['std_bit_speed']:.4f} ± {mw['se_std_bit_speed']:.4f} rad/s over "
        f"{mw['t0']:g}–{mw['t1']:g} s (the paper: around 0.14), mean {mw['mean_bit_speed']:.3f} rad/s"
    )

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no figures (pip install matplotlib)")
    else:
        args.out.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(r.time, r.bit_speed_rad_s, label="bit", lw=0.8)
        ax.plot(r.time, r.top_speed_rad_s, label="top", lw=0.8)
        ax.set(xlabel="time [s]", ylabel="speed [rad/s]", title="Fig. 3: stick-slip at 15 rad/s")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / "fig03_speeds.png", dpi=120)
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(m.time, m.std["bit_speed_rad_s"], lw=0.8)
        ax.set(
            xlabel="time [s]",
            ylabel="std of bit speed [rad/s]",
            title=f"Fig. 13: S₀ = 200, {m.summary['samples']} samples",
        )
        fig.tight_layout()
        fig.savefig(args.out / "fig13_std_bit_speed.png", dpi=120)
        print(f"figures: {args.out / 'fig03_speeds.png'}, {args.out / 'fig13_std_bit_speed.png'}")
    return 0 if w["stick_slip"] else 1


if __name__ == "__main__":
    sys.exit(main())
