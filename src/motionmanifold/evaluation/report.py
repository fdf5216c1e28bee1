"""``REPORT/report.md``: the tables of every measure per variant, the figures, and how it was made."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..dynamics.config import NetworkConfig
from ..fileio import atomic_open, atomic_write_json
from ..manifold.io import Manifold
from ..provenance import provenance
from ..viz.evaluation_plots import plot_heatmaps, plot_transition_curves
from .experiments import Stabilization
from .speed import SpeedSummary
from .types import Profile, VariantResult

REPORT = "report.md"
RESULTS = "results.json"
FIG_STABILIZATION = "fig4_stabilization.png"
FIG_TRANSITION = "fig6_transition.png"
# every file write_report writes into the report folder (what ``reproduce --force`` may delete)
REPORT_FILES = (REPORT, RESULTS, FIG_STABILIZATION, FIG_TRANSITION)


def _f(x: float, digits: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]


def write_report(
    out: Path,
    prof: Profile,
    results: Sequence[VariantResult],
    reference: Mapping[str, float],
    sigma: float,
    timings: Mapping[str, float],
    manifold: Manifold,
    reused: Sequence[str] = (),
    network: NetworkConfig | None = None,
    speed_baselines: Mapping[str, SpeedSummary] | None = None,
) -> Path:
    frames = manifold.frames
    names = frames.names
    heat = {f"DYN {r.variant}": r.stabilization.ratios for r in results}
    if results:
        heat = {"real trials (reference)": results[0].stabilization.reference, **heat}
    plot_heatmaps(heat, names, out / FIG_STABILIZATION)
    switch = prof.transition.before + 1
    curves = {r.variant: (r.transition.r_p, r.transition.r_q) for r in results}
    plot_transition_curves(curves, switch, prof.transition.control, out / FIG_TRANSITION)
    ref_diag = Stabilization.diagonal_mass(results[0].stabilization.reference) if results else float("nan")
    ref_near = (
        Stabilization.near_diagonal_mass(results[0].stabilization.reference) if results else float("nan")
    )
    st, tr = prof.stabilization, prof.transition
    lines = [
        f"# motionmanifold reproduction ({prof.name} profile)",
        "",
        f"Data: {len(names)} trials, {frames.Y.shape[0]} frames at {frames.fps:g} Hz; "
        f"seed {prof.train.seed}; MMD^2 (unbiased, Gaussian kernel) with bandwidth sigma = {sigma:.3f} "
        "(median heuristic over the training frames' standardized pose features).",
        "",
        "## Stabilization (paper Sec. 3.1, Fig. 4)",
        "",
        f"{st.phases} random phase(s) per trial, {st.frames} frames under default control, windows of "
        f"{st.window} frames labelled by the trial of lowest MMD^2. Diagonal mass: the share of windows "
        "labelled with their own initial trial (mean over trials); near-diagonal: within one trial in "
        "speed order.",
        "",
    ]
    rows = [["real trials (reference)", _f(ref_diag), _f(ref_near)]]
    rows += [
        [r.variant, _f(r.scalars()["diagonal_mass"]), _f(r.scalars()["near_diagonal_mass"])] for r in results
    ]
    lines += _table(["model", "diagonal mass", "near-diagonal mass"], rows)
    lines += ["", "![stabilization heatmaps](fig4_stabilization.png)", ""]
    lines += [
        "## Transition (paper Sec. 3.2, Fig. 6)",
        "",
        f"{tr.samples} samples: K = {tr.before} frames under target control by p, C = {tr.control} "
        f"by q, then {tr.after} frames of default control; every frame labelled by the lowest MMD^2 "
        f"over the {tr.label_window} frames ending at it. Samples not labelled p at the switch are dropped.",
        "",
    ]
    rows = []
    for r in results:
        s = r.scalars()
        rows.append(
            [
                r.variant,
                f"{int(s['transition_kept'])} / {int(s['transition_dropped'])}",
                _f(s["frames_to_half_r_q"], 0),
                _f(s["final_r_q"]),
                _f(s["area_r_q"]),
            ]
        )
    lines += _table(
        ["model", "kept / dropped", "frames to r_q = 0.5", "r_q at the end", "mean r_q after switch"], rows
    )
    lines += ["", "![transition curves](fig6_transition.png)", ""]
    lines += [
        "## Motion quality (beyond the paper)",
        "",
        "Foot skating: share of low-foot frame pairs (< 5 cm) sliding faster than 0.5 m/s. "
        "Jerk: mean |d^3 p/dt^3| of the joints. "
        "NPSS against the imitated (initial) trial; for the real trials, each trial's first half "
        "against its second half (a trial against itself would be 0 by definition). "
        "No bone-length column: poses are joint rotations on a fixed skeleton, so bone lengths "
        "are exact for every model. GP variance: mean along the stabilization paths "
        "(eq. 4; PCA has none). Speed error: relative error of the forward speed over the last "
        "second of a transition against the target trial's speed.",
        "",
    ]
    rows = [
        [
            "real trials",
            _f(reference["foot_skating"]),
            _f(reference["jerk"], 1),
            _f(reference["npss"]),
            "-",
            "-",
            "-",
        ]
    ]
    for r in results:
        rows.append(
            [
                r.variant,
                _f(r.foot_skating),
                _f(r.jerk, 1),
                _f(r.npss),
                _f(r.variance, 4),
                _f(r.speed_error),
                _f(r.val_loss, 4),
            ]
        )
    lines += _table(
        [
            "model",
            "foot skating",
            "jerk (m/s^3)",
            "NPSS",
            "GP variance",
            "speed error",
            "val loss",
        ],
        rows,
    )
    speed = [(r.variant, r.speed_control) for r in results if r.speed_control is not None]
    speed += list((speed_baselines or {}).items())
    if speed:
        sp = prof.speed
        lines += [
            "",
            "## Speed control (beyond the paper)",
            "",
            f"A commanded speed every {sp.step:g} m/s inside the trials' range, from the slowest and the "
            f"fastest trial, held from frame {sp.switch} for {sp.frames - sp.switch} frames "
            "(`--control 300:speed=V` with the defaults: the control window of the bracketing trial "
            "nearer the governor's blend speed, time-warped to the command, under a governor on the "
            "walked speed, and under the tracking recipe the confidence bound; control/speed.py). "
            "Error: the mean forward speed of the last "
            f"{sp.tail} frames against the command. Settled: the trailing 1-s speed within 0.1 m/s of the "
            "command from then on. Gait: stride and cadence within 10% of the real trials' "
            "speed-stride and speed-cadence lines at the command. Ramps 1.0 -> 1.8 -> 1.0 m/s over 4 s: "
            "RMS of the centred 1-s speed against the command 0.5 s earlier (the worse ramp). "
            "Aims: all within 0.05 m/s, settled within 90 frames, RMS <= 0.1 m/s, gait within 10%, "
            "skating and jerk no worse than the real trials' (Motion quality, above). The "
            "motion-matching row is the baseline a game developer would use (control/matching.py: "
            "nearest-frame search over pose and future-trajectory features of the same training "
            "frames, inertialized jumps), under the same commands and measures. With feet locked: "
            "the same syntheses' skating after `synthesize --foot-lock`'s IK (beyond the paper).",
            "",
        ]
        rows = []
        for name, c in speed:
            assert c is not None
            rows.append(
                [
                    name,
                    f"{c.commands}",
                    _f(c.mean_abs_error),
                    _f(c.max_abs_error),
                    f"{c.within_005:.0%}",
                    f"{c.settled_90:.0%}",
                    _f(c.median_settling, 0),
                    f"{c.gait_within_10:.0%}",
                    _f(c.skating),
                    _f(c.skating_locked),
                    _f(c.jerk, 1),
                    _f(c.ramp_rms),
                    f"{c.off_manifold}",
                ]
            )
        lines += _table(
            [
                "model",
                "syntheses",
                "mean abs error (m/s)",
                "max",
                "within 0.05",
                "settled in 90 frames",
                "median settling (frames)",
                "gait within 10%",
                "foot skating",
                "with feet locked",
                "jerk (m/s^3)",
                "ramp RMS (m/s)",
                "frames off manifold",
            ],
            rows,
        )
    for folder, recipe in (("figures", "paper"), ("figures-tracking", "tracking")):
        if (out / folder / "fig3_stabilization.png").exists():
            lines += [
                "",
                f"## Syntheses of the full DYN, {recipe} recipe (Fig. 3, Fig. 5)",
                "",
                f"![Fig. 3]({folder}/fig3_stabilization.png)",
                "",
                f"![Fig. 5]({folder}/fig5_transition.png)",
            ]
            if (out / folder / "speed_control.png").exists():
                lines += ["", f"![speed control]({folder}/speed_control.png)"]
            if (out / folder / "speed_change.gif").exists():
                lines += [
                    "",
                    f"![a step of the commanded speed, animated]({folder}/speed_change.gif)",
                    "",
                    "The animation's standing feet are locked by IK (`synthesize --foot-lock`, beyond "
                    "the paper); the figures and measures above are of the motion as synthesized.",
                ]
    lines += ["", "## How this was made", "", "Wall time per stage:", ""]
    lines += _table(["stage", "seconds"], [[k, f"{v:.1f}"] for k, v in timings.items()])
    if reused:
        lines += ["", f"Reused from an earlier run in this folder (same options): {', '.join(reused)}."]
    prov = provenance()
    lines += [
        "",
        f"Manifold: {prof.gplvm.as_dict()}",
        "",
        f"Training (paper recipe): {prof.train.as_dict()}",
        "",
        f"Training (tracking recipe): {prof.tracking.as_dict()}",
        "",
        f"Network (every variant; the variant field aside): {asdict(network or NetworkConfig())}",
        "",
        f"Stabilization experiment: {asdict(prof.stabilization)}",
        "",
        f"Transition experiment: {asdict(prof.transition)}",
        "",
        f"Speed control experiment: {asdict(prof.speed)}",
        "",
        f"Versions: {prov['versions']}",
        "",
        "Data hashes (sha256):",
        "",
    ]
    lines += [f"- `{k}`: `{v}`" for k, v in sorted(frames.hashes.items())]
    with atomic_open(out / REPORT) as fh:
        fh.write("\n".join(lines) + "\n")
    atomic_write_json(  # strict JSON: a measure that could not be taken (NaN) is written as null
        out / RESULTS,
        {
            "profile": prof.name,
            "variants": {r.variant: r.scalars() for r in results},
            "speed_control": {name: c.as_dict() for name, c in speed if c is not None},
            "reference": {**reference, "diagonal_mass": ref_diag, "near_diagonal_mass": ref_near},
            "stabilization_ratios": {
                r.variant: np.round(r.stabilization.ratios, 4).tolist() for r in results
            },
            "transition_curves": {
                r.variant: {
                    "r_p": r.transition.r_p.round(4).tolist(),
                    "r_q": r.transition.r_q.round(4).tolist(),
                }
                for r in results
            },
            "timings_s": dict(timings),
            "provenance": prov,
        },
    )
    return out / REPORT


__all__ = ["REPORT", "REPORT_FILES", "VariantResult", "write_report"]
