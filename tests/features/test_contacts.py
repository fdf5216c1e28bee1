from __future__ import annotations

import numpy as np

from motionmanifold.features.contacts import ContactConfig, fit_ground_plane, foot_contacts, gait_stats
from motionmanifold.features.summary import summarize
from motionmanifold.mocap.dataset import MocapDataset
from motionmanifold.mocap.skeleton import Skeleton


def test_ground_plane_fits_the_lower_envelope() -> None:
    rng = np.random.default_rng(0)
    x, z = rng.uniform(-1, 1, 500), rng.uniform(0, 5, 500)
    floor = 0.01 * x + 0.02 * z + 0.1
    lifted = rng.uniform(0, 0.3, 500) * (rng.uniform(size=500) < 0.5)  # half the points in swing
    pts = np.stack([x, floor + lifted, z], axis=1)
    a, b, c = fit_ground_plane(pts, band=0.02)
    assert abs(a - 0.01) < 2e-3 and abs(b - 0.02) < 2e-3 and abs(c - 0.1) < 5e-3


def _stepper(fps: float, tilt: float) -> tuple[np.ndarray, Skeleton]:
    """Two point-feet that alternate: 0.6 s planted, 0.4 s swinging 10 cm high, on a tilted floor."""
    sk = Skeleton(
        names=("root", "lfoot", "rfoot"), parents=(-1, 0, 0), offsets=np.zeros((3, 3)), dofs=((), (), ())
    )
    t = np.arange(int(4 * fps)) / fps
    pos = np.zeros((len(t), 3, 3))
    for j, phase in ((1, 0.0), (2, 0.5)):
        cycle = (t / 1.0 + phase) % 1.0
        swing = cycle >= 0.6
        s = np.where(swing, (cycle - 0.6) / 0.4, 0.0)
        stride = np.floor(t / 1.0 + phase) + np.where(swing, s, 0.0)
        z = 1.2 * stride
        pos[:, j, 2] = z
        pos[:, j, 1] = tilt * z + 0.1 * np.sin(np.pi * s) * swing
    pos[:, 0] = pos[:, 1:].mean(axis=1) + np.array([0, 0.9, 0])
    return pos, sk


def test_contacts_and_strides_of_a_synthetic_gait() -> None:
    fps = 60.0
    pos, sk = _stepper(fps, tilt=0.02)
    cfg = ContactConfig(feet={"left": ("lfoot",), "right": ("rfoot",)})
    fc = foot_contacts(pos, sk, fps, cfg)
    assert abs(fc.plane[1] - 0.02) < 1e-3
    for flags in fc.contacts.values():
        assert 0.5 < flags.mean() < 0.7  # planted 60% of the time
    g = gait_stats(pos, sk, fps, cfg)
    assert abs(g.stride_period - 1.0) < 0.05
    assert abs(g.stride_length - 1.2 * np.hypot(1, 0.0)) < 0.05
    assert g.n_strides >= 4


def test_no_full_stride_gives_nan() -> None:
    fps = 60.0
    pos, sk = _stepper(fps, tilt=0.0)
    g = gait_stats(pos[:30], sk, fps, ContactConfig(feet={"left": ("lfoot",), "right": ("rfoot",)}))
    assert g.n_strides == 0 and np.isnan(g.stride_length) and np.isnan(g.stride_period)


def test_real_gait_is_plausible(dataset: MocapDataset) -> None:
    rows = summarize(dataset)
    for r in rows:
        assert r.strides >= 2, r.name
        # stride length / period is the walking speed
        assert abs(r.stride_length_m / r.stride_period_s - r.speed_m_s) < 0.1 * r.speed_m_s, r.name
        assert 0.8 < r.stride_period_s < 1.6 and 1.1 < r.stride_length_m < 1.9, r.name
    by_name = {r.name: r for r in rows}
    # faster walking takes shorter strides in time
    assert (
        by_name["07_12"].stride_period_s < by_name["07_01"].stride_period_s < by_name["07_04"].stride_period_s
    )


def test_real_duty_factor_falls_with_speed(dataset: MocapDataset) -> None:
    duty = {}
    for m in dataset:
        fc = foot_contacts(m.joint_positions(), m.skeleton, m.fps)
        duty[m.name] = np.mean([f.mean() for f in fc.contacts.values()])
        # the tilted floor is found: about 2 cm rise per metre along the walk (z)
        assert 0.01 < fc.plane[1] < 0.03, m.name
    assert 0.55 < duty["07_04"] < 0.7 and 0.45 < duty["07_12"] < duty["07_04"]
