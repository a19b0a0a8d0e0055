"""`make reproduce`: the seed's scenarios on the emulator, next to the seed's figures.

Each scenario runs the real chain against the same emulator every other test uses (lockstep,
in process), prints the seed's figure, ours, and pass or fail against the "reproduced" column
of TARGETS.md, and writes the table (results.json) and one plot per scenario (PNG) under
runs/reproduce/. ``--survey N`` instead runs the anti-swing controllers on N seeded random
paths, to show how much of a swing reduction is the path's and how much the controller's.
A scenario's path and start pose are config/paths/reproduce_*.yaml; every run goes through
the service on the sim HAL (runtime.apps.sim.simulate_path), as `crane sim` does.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from config import CONFIG_DIR, load_crane
from plant_emulator.model import CraneEmulator
from plant_emulator.params import load_emulator
from runtime.apps.sim import SimResult, simulate_path
from runtime.core.chain import load_controller
from runtime.core.paths import PathSpec, load_path

OUT = Path("runs/reproduce")
AXES = ("slew", "main", "knuckle")
# what the scenarios read every tick: the tracking error and the swing, with the tip's motion
# for the forced-swing floor (the chain's other signals and the rest of the truth are not kept)
SIGNALS = [f"{s}{a}" for a in AXES for s in ("path.x_ref_", "x_")]
TRUTH = ("alpha_true", "beta_true", "tip_x", "tip_y", "slew_true")


@dataclasses.dataclass
class Row:
    scenario: str
    seed: str
    ours: str
    passed: bool


@functools.cache
def scenario_path(name: str) -> PathSpec:
    """A scenario's path file (config/paths/NAME.yaml): its points and its start pose."""
    return load_path(CONFIG_DIR / "paths" / f"{name}.yaml", load_crane(), AXES)


def points_of(name: str) -> list[list[float]]:
    spec = scenario_path(name)
    return spec.resolve([spec.start[a] for a in AXES])


def start_of(name: str) -> dict[str, float]:
    return dict(scenario_path(name).start)


def knuckle_cycles(n: int) -> list[list[float]]:
    """Paper B style: the knuckle cylinder back and forth ``n`` times, slew and main still."""
    return points_of("reproduce_b") * n


def simulate(
    controller: str,
    points,
    mismatch: dict | None = None,
    payload: float = 0.0,
    alpha0: float = 0.0,
    impulse: tuple[float, float, float] | None = None,
    hold_s: float = 1.0,
    overrides: dict | None = None,
    prepare=None,
    *,
    start: str,
    swing: bool = True,
):
    """One lockstep run through the service on the sim HAL; ``mismatch`` scales emulator
    cylinder parameters (name -> factors), ``overrides`` sets block parameters
    ({block: {param: value}}) before the run, ``prepare(chain)``, if given, runs last before
    the path starts (to load saved gains); ``start`` names the scenario path file whose start
    pose the crane rests in first; ``swing``: record the payload swing and the tip (TRUTH)."""
    from io_drivers.sim import SimHal  # the sim backend, loaded only where it is chosen

    params = load_emulator()
    for cyl, factors in (mismatch or {}).items():
        c = params.cylinder(cyl)
        for attr, f in factors.items():
            setattr(c, attr, getattr(c, attr) * f)
    emu = CraneEmulator(params)
    emu.reset(pose=start_of(start), payload_mass=payload, alpha=alpha0)
    hal = SimHal(emu)  # its first tick at rest gives the first sample, before any kick
    if impulse is not None:
        emu.payload_impulse(impulse)
    cfg = load_controller(CONFIG_DIR / "controllers" / f"{controller}.yaml")
    chain_of = []

    def before_start(chain) -> None:
        for block, values in (overrides or {}).items():
            for name, value in values.items():
                setattr(chain.block(block), name, value)
        if prepare is not None:
            prepare(chain)
        chain_of.append(chain)

    res = simulate_path(
        cfg,
        hal,
        points,
        settle_s=hold_s,
        signals=SIGNALS,
        truth=TRUTH if swing else (),
        prepare=before_start,
    )
    return res, chain_of[0], params


def rms_after(res: SimResult, axis: str, fraction: float) -> float:
    """RMS position error over the last ``fraction`` of the run (after convergence)."""
    e = res[f"path.x_ref_{axis}"] - res[f"x_{axis}"]
    tail = e[int(len(e) * (1 - fraction)) :]
    return float(np.sqrt(np.mean(tail**2)))


# 50 back-and-forth strokes, about 2200 s: from zero the MIT states settle in about 1100 s
# here (the seed: 400 s), so the last quarter is "after convergence" for both rules. 100
# points are more than one path holds (MAX_POINTS): they run as paths back to back
# (simulate_path), which gives the figures of one 100-point path to the digits printed.
CYCLES = 50
AFTER = 0.25
# the seed's effect is -23 %: a pass needs a clear reduction, not a difference in the noise
B1_MARGIN = 0.95


def b1(cycles: int = CYCLES) -> Row:
    pts = knuckle_cycles(cycles)
    fixed, _, _ = simulate("path_p_ff", pts, start="reproduce_b", swing=False)
    mit, chain, _ = simulate("adaptive_mit", pts, start="reproduce_b", swing=False)
    f, m = rms_after(fixed, "knuckle", AFTER), rms_after(mit, "knuckle", AFTER)
    z = chain.block("aff_knuckle").gains()
    ideal = _knuckle_model()
    _plot_errors(
        "B1_error", "B1: knuckle position error, ideal model", {"fixed": fixed, "MIT": mit}
    )
    return Row(
        "B1 adaptive FF (MIT), ideal model",
        "1.6 mm vs 2.1 mm fixed (-23 %)",
        f"{m * 1e3:.3f} mm vs {f * 1e3:.3f} mm fixed ({100 * (m / f - 1):+.1f} %); "
        f"z+ {z['z_out']:.2f} ({100 * (z['z_out'] / ideal.kff_out - 1):+.1f} % of the ideal "
        f"gain), z- {z['z_in']:.2f} ({100 * (z['z_in'] / ideal.kff_in - 1):+.1f} %)",
        m < B1_MARGIN * f,
    )


def _knuckle_model():
    """The controller's crane model of the knuckle cylinder (kff = A / Qmax, the ideal gains)."""
    cfg = load_controller(CONFIG_DIR / "controllers" / "path_p_ff.yaml")
    return cfg.crane.actuators["knuckle"]


# the valve delivers 20 % more flow and the piston area is 20 % smaller than the controller's
# model (crane file kff = A / Qmax): the fixed gain overdrives, and the two directions are off
# by different factors (out 0.8 / 1.2, in 1 / 1.2), so the ratio z- / z+ has to change
B2_MISMATCH = {"knuckle": {"qmax": 1.2, "area_a": 0.8}}


def b2(cycles: int = CYCLES) -> Row:
    pts = knuckle_cycles(cycles)
    fixed, _, _ = simulate("path_p_ff", pts, B2_MISMATCH, start="reproduce_b", swing=False)
    mit, chain, _ = simulate("adaptive_mit", pts, B2_MISMATCH, start="reproduce_b", swing=False)
    ss, _, _ = simulate("adaptive_sign_sign", pts, B2_MISMATCH, start="reproduce_b", swing=False)
    f, m, s = (rms_after(r, "knuckle", AFTER) for r in (fixed, mit, ss))
    z = chain.block("aff_knuckle").gains()
    model = _knuckle_model()
    area_ratio = model.kff_in / model.kff_out  # the controller model's A_b / A_a
    ratio = z["z_in"] / z["z_out"]
    _plot_errors(
        "B2_error",
        "B2: knuckle position error, model off by 20 %",
        {"fixed": fixed, "MIT": mit, "sign-sign": ss},
    )
    ok = m <= 0.3 * f and abs(ratio / area_ratio - 1) > 0.05
    return Row(
        "B2 adaptive FF, model off by 20 %",
        "5.2 MIT / 5.3 sign-sign vs 24.9 mm fixed (-80 %)",
        f"{m * 1e3:.2f} MIT / {s * 1e3:.2f} sign-sign vs {f * 1e3:.2f} mm fixed "
        f"({100 * (m / f - 1):+.0f} %); "
        f"z-/z+ {ratio:.3f} vs model area ratio {area_ratio:.3f}",
        ok,
    )


def swing_angles(res) -> tuple[np.ndarray, np.ndarray]:
    return res["alpha_true"], res["beta_true"]


def swing_rms(res) -> tuple[float, float]:
    a, b = swing_angles(res)
    return float(np.sqrt(np.mean(a**2))), float(np.sqrt(np.mean(b**2)))


def forced_swing_floor(
    res, zeta: float, wire_length: float, ts: float = 0.01
) -> tuple[float, float]:
    """RMS (alpha, beta) of a linear pendulum with damping ratio ``zeta`` hanging from the tip
    as it moved in ``res``. Tip velocity feedback (Eq. 3.28-3.29) adds damping but leaves the
    forced angle -a_tip/g of an accelerating tip, so this is what an anti-swing of that
    damping can at best reach on the run's tip motion: the floor under the "-80 %" rows.
    The pendulum swings in the world frame and is read in the slew frame, as the truths are
    (alpha radial, beta tangential), so a slewing tip's centripetal pull shows in alpha.
    ``res`` gives the columns tip_x, tip_y and slew_true by name (a SimResult).
    """
    tip = np.column_stack([res["tip_x"], res["tip_y"]])
    slew = res["slew_true"]
    acc = np.gradient(np.gradient(tip, ts, axis=0), ts, axis=0)
    wn = math.sqrt(9.81 / wire_length)
    theta, rate = np.zeros(2), np.zeros(2)
    world = np.empty((len(acc), 2))
    for k, a in enumerate(acc):  # semi-implicit Euler; theta[0] swings with world x, [1] with y
        rate += ts * (-2 * zeta * wn * rate - wn * wn * theta - a / wire_length)
        theta += ts * rate
        world[k] = theta
    c, s = np.cos(slew), np.sin(slew)
    radial = c * world[:, 0] + s * world[:, 1]
    tangential = -s * world[:, 0] + c * world[:, 1]
    return float(np.sqrt(np.mean(radial**2))), float(np.sqrt(np.mean(tangential**2)))


def removed_share(none: float, ours: float, floor: float) -> float:
    """Share of the removable swing (what lies above the forced floor) the controller removed."""
    return (none - ours) / (none - floor) if none > floor else math.nan


def band_rms(x: np.ndarray, lo_hz: float, hi_hz: float, ts: float = 0.01) -> float:
    """RMS of ``x`` in the band lo..hi Hz (zero-phase 4th-order Butterworth)."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, [lo_hz, hi_hz], btype="band", fs=1.0 / ts, output="sos")
    return float(np.sqrt(np.mean(sosfiltfilt(sos, x) ** 2)))


def damping_from_decay(alpha: np.ndarray, ts: float, wire_length: float) -> float:
    """Damping ratio of a released swing: least-squares fit of a damped sinusoid
    A exp(-zeta wn t) sin(wn sqrt(1 - zeta^2) t + phi) over the first two pendulum periods."""
    from scipy.optimize import OptimizeWarning, curve_fit

    wn = math.sqrt(9.81 / wire_length)
    n = round(2 * 2 * math.pi / wn / ts)
    t = np.arange(min(n, len(alpha))) * ts
    y = alpha[: len(t)]

    def model(t, amp, zeta, phi):
        z = min(max(zeta, 0.0), 0.99)
        return amp * np.exp(-z * wn * t) * np.sin(wn * math.sqrt(1 - z * z) * t + phi)

    with warnings.catch_warnings():  # a point estimate: its covariance is not used
        warnings.simplefilter("ignore", OptimizeWarning)
        (_amp, zeta, _phi), _ = curve_fit(
            model, t, y, p0=(np.max(np.abs(y)), 0.2, 0.0), maxfev=20000
        )
    return float(min(max(zeta, 0.0), 0.99))


# the scenario paths and their start poses: config/paths/reproduce_*.yaml
def path_2d() -> list[list[float]]:
    return points_of("reproduce_c1")


def path_3d() -> list[list[float]]:
    return points_of("reproduce_c2")


ZETA_DESIGN = 5.0 / (2 * math.sqrt(2.0 * 9.81))  # Eq. 3.47 at ka 5 m/s, Lw 2 m
# the band of the slew drive's oscillation (2.4 Hz here), well above the 0.35 Hz swing
BETA_BAND_HZ = (1.0, 5.0)


def _plot(name: str, title: str, series: dict[str, tuple], ylabel: str) -> str:
    """One figure of time series (label -> (values, axis title[, start time s])), written to
    runs/reproduce; series with the same axis title share a panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({value[1] for value in series.values()})
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 3 * len(panels)), squeeze=False)
    for label, (y, panel, *start) in series.items():
        ax = axes[panels.index(panel), 0]
        ax.plot((start[0] if start else 0.0) + np.arange(len(y)) * 0.01, y, label=label, lw=0.8)
        ax.set_title(panel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _plot_errors(name: str, title: str, runs: dict[str, SimResult]) -> str:
    """Knuckle error of each run, whole and over the last AFTER share (where the RMS is taken)."""
    series = {}
    for label, r in runs.items():
        e = (r["path.x_ref_knuckle"] - r["x_knuckle"]) * 1e3
        k0 = int(len(e) * (1 - AFTER))
        series[label] = (e, "a: knuckle e = x_ref - x")
        series[f"{label} "] = (e[k0:], "b: the last quarter, where the RMS is taken", k0 * 0.01)
    return _plot(name, title, series, "mm")


def c1() -> Row:
    """2D anti-swing (Paper C): swing reduction on a main + knuckle path, the closed-loop
    damping of a kicked payload against Eq. 3.47, and what a too-high ka does."""
    none, _, _ = simulate("no_anti_swing", path_2d(), payload=62.5, start="reproduce_c1")
    anti, _, _ = simulate("anti_swing_2d", path_2d(), payload=62.5, start="reproduce_c1")
    a0, _ = swing_rms(none)
    a1, _ = swing_rms(anti)
    floor, _ = forced_swing_floor(none, ZETA_DESIGN, 2.0)
    hold = [[start_of("reproduce_c1")[a] for a in AXES]]  # the kicked payload, crane held
    zeta, late = {}, {}
    for ka in (5.0, 30.0, 60.0):
        res, _, _ = simulate(
            "anti_swing_2d",
            hold,
            payload=62.5,
            impulse=(6.0, 0.0, 0.0),
            hold_s=20.0,
            overrides={"swing": {"ka": ka}},
            start="reproduce_c1",
        )
        alpha = swing_angles(res)[0]
        k0 = int(np.argmax(np.abs(alpha[:150])))  # the first swing peak after the kick
        zeta[ka] = damping_from_decay(alpha[k0:], 0.01, 2.0)
        late[ka] = float(np.sqrt(np.mean(alpha[-600:] ** 2)))  # the last 6 s: decayed, or not
    ok = a1 <= 0.2 * a0 and abs(zeta[5.0] / ZETA_DESIGN - 1) <= 0.2
    high = ", ".join(f"ka {k:g}: rms after 14 s {v * 1e3:.1f} mrad" for k, v in late.items())
    _plot(
        "C1_alpha",
        "C1: payload angle alpha on the 2D path",
        {
            "no anti-swing": (swing_angles(none)[0] * 1e3, "alpha"),
            "anti-swing ka 5": (swing_angles(anti)[0] * 1e3, "alpha"),
        },
        "mrad",
    )
    return Row(
        "C1 2D anti-swing, ka 5 m/s, Lw 2 m",
        "swing strongly reduced; unstable at high ka",
        f"rms alpha {a0 * 1e3:.1f} -> {a1 * 1e3:.1f} mrad ({100 * (a1 / a0 - 1):+.0f} %; "
        f"forced-swing floor {floor * 1e3:.1f}, {100 * (floor / a0 - 1):+.0f} %; "
        f"{100 * removed_share(a0, a1, floor):.0f} % of the swing above it removed); "
        f"zeta {zeta[5.0]:.2f} vs Eq. 3.47 {ZETA_DESIGN:.2f}; {high}",
        ok,
    )


def c2() -> Row:
    """3D anti-swing with slew pressure feedback (Paper E) on a 3-actuator path."""
    names = ("no_anti_swing", "anti_swing_3d", "anti_swing_3d_pf")
    runs = {n: simulate(n, path_3d(), payload=62.5, start="reproduce_c2")[0] for n in names}
    sw = {n: swing_rms(r) for n, r in runs.items()}
    (a0, b0), (a1, b1_), (a2, b2_) = (sw[n] for n in names)
    fa, fb = forced_swing_floor(runs["no_anti_swing"], ZETA_DESIGN, 2.0)
    # the slew-induced oscillation of beta: its content in the band of the slew drive
    osc = {n: band_rms(swing_angles(r)[1], *BETA_BAND_HZ) for n, r in runs.items()}
    err = {
        n: {a: rms_after(r, a, 1.0) for a in ("slew", "main", "knuckle")} for n, r in runs.items()
    }
    pf_removes = osc["anti_swing_3d_pf"] <= 0.5 * osc["anti_swing_3d"]
    ok = a2 <= 0.15 * a0 and b2_ <= 0.15 * b0 and pf_removes
    label = {"no_anti_swing": "none", "anti_swing_3d": "AS", "anti_swing_3d_pf": "AS+PF"}
    cost = "; ".join(
        f"{label[n]}: es {e['slew'] * 1e3:.2f} mrad "
        f"em {e['main'] * 1e3:.2f} ek {e['knuckle'] * 1e3:.2f} mm"
        for n, e in err.items()
    )
    series = {}
    for n, r in runs.items():
        a, b = swing_angles(r)
        series[f"{label[n]} alpha"] = (a * 1e3, "alpha")
        series[f"{label[n]} beta"] = (b * 1e3, "beta")
    _plot("C2_swing", "C2: swing angles, none / AS / AS+PF", series, "mrad")
    return Row(
        "C2 3D anti-swing + slew pressure fb",
        "alpha 21.21 -> 2.52, beta 16.97 -> 1.47 mrad (-90 %)",
        f"alpha {a0 * 1e3:.2f} -> {a1 * 1e3:.2f} (AS) -> {a2 * 1e3:.2f} (AS+PF) "
        f"({100 * (a2 / a0 - 1):+.0f} %), "
        f"beta {b0 * 1e3:.2f} -> {b1_ * 1e3:.2f} -> {b2_ * 1e3:.2f} mrad "
        f"({100 * (b2_ / b0 - 1):+.0f} %); forced-swing floor alpha {fa * 1e3:.2f} "
        f"({100 * (fa / a0 - 1):+.0f} %), beta {fb * 1e3:.2f} ({100 * (fb / b0 - 1):+.0f} %); "
        f"swing above the floor removed: alpha {100 * removed_share(a0, a2, fa):.0f} %, "
        f"beta {100 * removed_share(b0, b2_, fb):.0f} %; "
        f"beta {BETA_BAND_HZ[0]:g}-{BETA_BAND_HZ[1]:g} Hz "
        f"{osc['anti_swing_3d'] * 1e3:.2f} (AS) -> {osc['anti_swing_3d_pf'] * 1e3:.2f} mrad "
        f"(AS+PF); {cost}",
        ok,
    )


SCENARIOS = {"B1": b1, "B2": b2, "C1": c1, "C2": c2}

# the workspace the random paths sample (the knuckle kept off its stretched-out singularity)
SURVEY_RANGES = {"slew": (-1.5, 1.5), "main": (1.30, 1.60), "knuckle": (1.45, 1.80)}


def random_path(rng: np.random.Generator, planar: bool) -> list[list[float]]:
    """3 to 6 random points in SURVEY_RANGES (slew still when ``planar``), back to the start."""
    pts = []
    for _ in range(int(rng.integers(3, 7))):
        slew = 0.0 if planar else round(float(rng.uniform(*SURVEY_RANGES["slew"])), 2)
        main, knuckle = (
            round(float(rng.uniform(*SURVEY_RANGES[a])), 3) for a in ("main", "knuckle")
        )
        pts.append([slew, main, knuckle])
    home = start_of("reproduce_c1" if planar else "reproduce_c2")
    return [*pts, [home[a] for a in AXES]]


def survey(n: int, seed: int) -> list[dict]:
    """The C1 and C2 controllers on ``n`` seeded random paths each: how far the reduction and
    the forced-swing floor move with the path, i.e. how much a "-80 %" row says about the
    controller and how much about the path it was measured on."""
    rng = np.random.default_rng(seed)
    rows = []
    for planar, controller in ((True, "anti_swing_2d"), (False, "anti_swing_3d_pf")):
        for _ in range(n):
            pts = random_path(rng, planar)
            home = "reproduce_c1" if planar else "reproduce_c2"  # the start the path returns to
            none = simulate("no_anti_swing", pts, payload=62.5, start=home)[0]
            ours = simulate(controller, pts, payload=62.5, start=home)[0]
            floor = forced_swing_floor(none, ZETA_DESIGN, 2.0)
            rms0, rms1 = swing_rms(none), swing_rms(ours)
            row = {"controller": controller, "points": pts, "duration_s": round(none.t[-1], 1)}
            for i, angle in enumerate(("alpha", "beta")[: 1 if planar else 2]):
                r0, r1, f = rms0[i], rms1[i], floor[i]
                row[angle] = {
                    "none_mrad": r0 * 1e3,
                    "ours_mrad": r1 * 1e3,
                    "floor_mrad": f * 1e3,
                    "change": r1 / r0 - 1,
                    "floor_change": f / r0 - 1,
                    # None where the swing never rose above the floor (nothing to remove)
                    "removed_share": None if r0 <= f else removed_share(r0, r1, f),
                }
            rows.append(row)
    return rows


def print_survey(rows: list[dict]) -> None:
    print(
        f"{'controller':<18} {'path':>6}  {'angle':<6} {'none':>6} {'ours':>6} {'floor':>6} "
        f"{'change':>7} {'floor':>7} {'removed':>8}"
    )
    for row in rows:
        for angle in ("alpha", "beta"):
            if angle in row:
                a = row[angle]
                print(
                    f"{row['controller']:<18} {row['duration_s']:>5.0f}s  {angle:<6} "
                    f"{a['none_mrad']:>6.1f} {a['ours_mrad']:>6.1f} {a['floor_mrad']:>6.1f} "
                    f"{100 * a['change']:>+6.0f}% {100 * a['floor_change']:>+6.0f}% "
                    + (
                        f"{100 * a['removed_share']:>7.0f}%"
                        if a["removed_share"] is not None
                        else "      -"
                    )
                )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="crane reproduce", description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", help=f"subset of {', '.join(SCENARIOS)}")
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--survey",
        type=int,
        metavar="N",
        help="instead: the C1 and C2 controllers on N seeded random paths each (survey.json)",
    )
    ap.add_argument("--seed", type=int, default=1, help="the survey's random seed (default 1)")
    args = ap.parse_args(argv)
    if args.survey is not None:
        if args.survey < 1:
            print(f"crane reproduce: --survey needs N >= 1, got {args.survey}", file=sys.stderr)
            return 2
        rows = survey(args.survey, args.seed)
        if args.json:
            print(json.dumps(rows, indent=2))
        else:
            print_survey(rows)
        OUT.mkdir(parents=True, exist_ok=True)
        (OUT / "survey.json").write_text(json.dumps(rows, indent=2))
        return 0
    names = args.scenarios or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        print(
            f"crane reproduce: unknown scenario {unknown} (known: {', '.join(SCENARIOS)})",
            file=sys.stderr,
        )
        return 2
    rows = [SCENARIOS[n]() for n in names]
    if args.json:
        print(json.dumps([dataclasses.asdict(r) for r in rows], indent=2))
    else:
        print(f"{'scenario':<36} {'the seed':<48} {'ours':<70} result")
        for r in rows:
            print(f"{r.scenario:<36} {r.seed:<48} {r.ours:<70} {'PASS' if r.passed else 'FAIL'}")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "results.json").write_text(json.dumps([dataclasses.asdict(r) for r in rows], indent=2))
    return 0 if all(r.passed for r in rows) else 1
