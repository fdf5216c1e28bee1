"""The public Python API: one call each to load, start, command, step and export, the same motion
as the schedule-driven synthesis, and one-line errors for bad arguments."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import motionmanifold as mm
from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.schedule import ControlSegment, Start
from motionmanifold.control.speed import SpeedTarget
from motionmanifold.control.synthesis import SynthesisConfig, synthesize, to_motion
from motionmanifold.mocap.bvh import read_bvh

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run(trained_run: Path) -> mm.Run:
    return mm.load(trained_run)


def frames_of(crowd: mm.Crowd, steps: int) -> list[mm.Frame]:
    return [crowd.frame, *crowd.run(steps)]


def test_the_package_exports_the_api_lazily() -> None:
    assert mm.load is mm.api.load and issubclass(mm.MotionManifoldError, Exception)
    with pytest.raises(AttributeError):
        _ = mm.no_such_name  # type: ignore[attr-defined]


def test_load_checks_the_run(tmp_path: Path, trained_run: Path) -> None:
    with pytest.raises(mm.MotionManifoldError, match="no such run folder"):
        mm.load(tmp_path / "missing")
    with pytest.raises(mm.MotionManifoldError, match=r"no manifold\.npz"):
        mm.load(tmp_path)
    with pytest.raises(mm.MotionManifoldError, match="no trained model"):
        mm.load(trained_run, variant="no-attention")
    run = mm.load(trained_run)
    assert run.recipe == "tracking" and run.trials == ("07_04", "07_12") and run.fps == 60.0
    lo, hi = run.speed_range
    assert 0.8 < lo < 1.0 < 1.8 < hi < 2.0


def test_a_sequence_of_commands_under_hold_is_the_synthesis_of_its_schedule(run: mm.Run) -> None:
    """Trial, release (hold it), speed, then a ramp from that speed: the crowd and `synthesize`
    under the same schedule with default "hold" make the same frames."""
    lo, hi = run.speed_range
    v1, v2 = round(lo + 0.3 * (hi - lo), 2), round(lo + 0.7 * (hi - lo), 2)
    crowd = run.controller(starts=["07_04@0.3"], default="hold")
    frames = [crowd.frame]
    crowd.set_target("07_12")
    frames += crowd.run(10)
    crowd.release()
    frames += crowd.run(10)
    assert crowd.commands() == ["hold 07_12"]
    crowd.set_speed(v1)
    frames += crowd.run(10)
    crowd.set_speed(v2, over=0.5)
    frames += crowd.run(40)
    schedule = [
        ControlSegment(1, 10, trial="07_12"),
        ControlSegment(21, 10, speed=SpeedTarget.hold(v1)),
        ControlSegment(31, None, speed=SpeedTarget(v1, v2, 30)),
    ]
    syn = synthesize(run.ctx, [Start("07_04", 0.3)], [schedule], SynthesisConfig(frames=71, default="hold"))
    assert np.allclose(np.stack([f.latent[0] for f in frames]), syn.latents[0], atol=1e-6)
    assert syn.control[0][15] == "hold 07_12" and syn.speed_command is not None
    assert syn.speed_command[0][31] == pytest.approx(v1) and syn.speed_command[0][61:] == pytest.approx(v2)


@pytest.mark.parametrize("command", ["default", "target", "speed"])
def test_stepping_the_crowd_is_the_synthesis_of_the_same_schedule(run: mm.Run, command: str) -> None:
    """The API and `synthesize` run the same Algorithm 1: equal latents, poses, roots and joints."""
    steps, mid = 40, round(sum(run.speed_range) / 2, 2)
    crowd = run.controller(starts=["07_04@0.3", "07_12@0.5"])
    schedules: list[list[ControlSegment]] = [[], []]
    if command == "target":
        crowd.set_target(["07_12", None])
        schedules[0] = [ControlSegment(1, None, trial="07_12")]
    elif command == "speed":
        crowd.set_speed([mid, None])
        schedules[0] = [ControlSegment(1, None, speed=SpeedTarget.hold(mid))]
    frames = frames_of(crowd, steps)
    assert len(frames) == steps + 1 and crowd.commands()[1] == ""
    ctx: SynthesisContext = run.ctx
    syn = synthesize(
        ctx, [Start("07_04", 0.3), Start("07_12", 0.5)], schedules, SynthesisConfig(frames=steps + 1)
    )
    latents = np.stack([f.latent for f in frames], axis=1)
    poses = np.stack([f.pose for f in frames], axis=1)
    assert np.allclose(latents, syn.latents, atol=1e-6) and np.allclose(poses, syn.poses, atol=1e-6)
    for b in range(2):
        motion = to_motion(ctx, syn, b)
        roots = np.stack([f.root[b] for f in frames])
        assert np.allclose(roots, motion.root_positions, atol=1e-9)
        assert np.allclose(frames[-1].joints[b], motion.joint_positions()[-1], atol=1e-9)
        assert np.allclose(run.to_motion(frames, b).root_positions, motion.root_positions, atol=1e-9)
    assert frames[-1].joints.shape == (2, run.skeleton.n_joints, 3)
    assert np.linalg.norm(frames[-1].root[0] - frames[0].root[0]) > 0.1  # it walked


def test_warm_up_makes_the_nearest_blends_table(trained_run: Path) -> None:
    run = mm.load(trained_run)
    run.warm_up(precision="float32")
    assert set(run.ctx._decoded_projections) == {"float32"}
    assert len(run.ctx._decoded_projections["float32"]) == len(run.ctx.track_X)


def test_speed_ramps_from_the_walked_speed_and_commands_are_reported(run: mm.Run) -> None:
    crowd = run.controller(starts="07_04@0.3")
    crowd.run(70)
    lo, hi = run.speed_range
    walked = float(np.clip(crowd.frame.speed[0], lo, hi))  # a ramp starts inside the trials' range
    crowd.set_speed(1.6, over=1.0)
    assert crowd.commands() == [f"speed={round(walked, 3):g}..1.6"]
    crowd.run(30)
    assert crowd.driver.commanded_speed(0) == pytest.approx(walked + (1.6 - walked) * 30 / 60)
    crowd.set_target([[0.0] * run.ctx.latent.dim])
    assert crowd.commands() == [",".join(["0"] * run.ctx.latent.dim)]
    crowd.release()
    assert crowd.commands() == [""]


def test_default_hold_keeps_the_start_trial_and_the_last_command(run: mm.Run) -> None:
    crowd = run.controller(starts=["07_04@0.3", "07_12@0.1"], default="hold")
    assert crowd.commands() == ["hold 07_04", "hold 07_12"]
    crowd.set_speed([1.5, None])
    crowd.step()
    crowd.release()
    assert crowd.commands() == ["hold speed=1.5", "hold 07_12"]


def test_placement_moves_and_turns_each_character(run: mm.Run) -> None:
    a = run.controller(starts=["07_04@0.3"])
    b = run.controller(starts=["07_04@0.3"], positions=[(2.0, -1.0)], headings=[np.pi / 2])
    fa, fb = frames_of(a, 30), frames_of(b, 30)
    assert fb[0].root[0, [0, 2]] == pytest.approx([2.0, -1.0])
    da = fa[-1].root[0] - fa[0].root[0]
    db = fb[-1].root[0] - fb[0].root[0]
    # the same walk, turned by 90 degrees about y: (x, z) -> (z, -x)
    assert db[[0, 2]] == pytest.approx([da[2], -da[0]], abs=1e-9)


def test_write_bvh_round_trips(run: mm.Run, tmp_path: Path) -> None:
    crowd = run.controller(starts=["07_04@0.3", "07_12@0.5"])
    frames = frames_of(crowd, 50)
    out = run.write_bvh(tmp_path / "walk.bvh", frames, character=1)
    back = read_bvh(out)
    assert back.n_frames == 51 and back.fps == pytest.approx(60.0)
    assert np.allclose(back.joint_positions()[-1], frames[-1].joints[1], atol=1e-4)
    with pytest.raises(mm.MotionManifoldError, match="does not exist"):
        run.write_bvh(tmp_path / "nope" / "a.bvh", frames)
    with pytest.raises(mm.MotionManifoldError, match=r"name a \.bvh file"):
        run.write_bvh(tmp_path / "a.txt", frames)
    with pytest.raises(mm.MotionManifoldError, match="no character 2"):
        run.to_motion(frames, 2)


def test_foot_lock_on_export_moves_only_the_legs(run: mm.Run, tmp_path: Path) -> None:
    crowd = run.controller(starts=["07_04@0.3"])
    frames = [crowd.frame, *crowd.run(240)]
    plain, locked = run.to_motion(frames), run.to_motion(frames, foot_lock=True)
    np.testing.assert_array_equal(locked.root_positions, plain.root_positions)
    head = run.skeleton.index("head")
    p0, p1 = plain.joint_positions(), locked.joint_positions()
    np.testing.assert_allclose(p1[:, head], p0[:, head], atol=1e-12)
    feet = [run.skeleton.index(n) for n in ("lfoot", "rfoot")]
    assert np.abs(p1[:, feet] - p0[:, feet]).max() > 1e-3
    out = run.write_bvh(tmp_path / "locked.bvh", frames, foot_lock=True)
    np.testing.assert_allclose(read_bvh(out).joint_positions(), p1, atol=1e-4)
    rec = mm.Recording(run)
    for f in frames:
        rec.add(f)
    np.testing.assert_allclose(rec.to_motion(foot_lock=True).joint_positions(), p1, atol=1e-4)
    with pytest.raises(mm.MotionManifoldError, match="foot_lock must be True or False"):
        run.to_motion(frames, foot_lock="yes")  # type: ignore[arg-type]


def test_bad_arguments_get_one_line_errors(run: mm.Run) -> None:
    for starts, words in [
        ([], "starts is empty"),
        (["07_99@0.3"], "no trial '07_99'"),
        (["07_04@1.5"], "phase"),
    ]:
        with pytest.raises(mm.MotionManifoldError, match=words):
            run.controller(starts=starts)
    with pytest.raises(mm.MotionManifoldError, match="default must be"):
        run.controller(starts=["07_04"], default="stay")
    with pytest.raises(mm.MotionManifoldError, match="positions needs 2"):
        run.controller(starts=["07_04", "07_12"], positions=[(0.0, 0.0)])
    crowd = run.controller(starts=["07_04@0.3", "07_12@0.5"])
    hi = run.speed_range[1]
    cases = [
        (lambda: crowd.set_speed([1.2]), "set_speed: 1 values for 2 characters"),
        (lambda: crowd.set_speed(-1.0), "not a positive speed"),
        (lambda: crowd.set_speed(hi + 1), "outside the trials' speeds"),
        (lambda: crowd.set_speed(1.2, over=-1), "over must be >= 0"),
        (lambda: crowd.set_target("07_99"), "no trial '07_99'"),
        (lambda: crowd.set_target([[1.0, 2.0], None]), "needs 3 finite values"),
        (lambda: crowd.set_target(3), "neither a trial name"),
        (lambda: crowd.run(-1), "frames must be >= 0"),
    ]
    for call, words in cases:
        with pytest.raises(mm.MotionManifoldError, match=re.escape(words)):
            call()
    assert crowd.commands() == ["", ""]
    # a list whose second value is bad changes no character, and the error is one line
    for call in (lambda: crowd.set_speed([1.2, hi + 1]), lambda: crowd.set_target(["07_12", "07_99"])):
        with pytest.raises(mm.MotionManifoldError) as err:
            call()
        assert "\n" not in str(err.value)
        assert crowd.commands() == ["", ""]
    # wrong types get the same one-line error, not a TypeError or an IndexError
    frames = frames_of(crowd, 2)
    for call, words in [
        (lambda: crowd.run(2.5), "frames must be >= 0"),
        (lambda: run.controller(starts=[3]), "starts must be strings"),  # type: ignore[list-item]
        (lambda: run.controller(starts=["07_04"], speed="fast"), "SpeedConfig"),  # type: ignore[arg-type]
        (lambda: run.to_motion(frames, 1.5), "no character 1.5"),  # type: ignore[arg-type]
        (lambda: crowd.set_speed(True), "not a positive speed"),
        (lambda: crowd.set_speed(1.2, over=True), "over must be >= 0"),
        (lambda: mm.load("x", device="tpu"), "device must be cpu or cuda"),
    ]:
        with pytest.raises(mm.MotionManifoldError, match=re.escape(words)):
            call()


def test_numpy_numbers_are_numbers(run: mm.Run) -> None:
    crowd = run.controller(starts=["07_04@0.3", "07_12@0.5"])
    crowd.set_speed(np.float32(1.25))
    assert crowd.commands() == ["speed=1.25", "speed=1.25"]
    crowd.set_speed(np.array([1.2, 1.3]), over=np.float32(1))
    assert all(c.endswith(("..1.2", "..1.3")) for c in crowd.commands())
    crowd.set_target(np.zeros(run.ctx.latent.dim, dtype=int))  # one latent point for all
    assert crowd.commands() == [",".join(["0"] * run.ctx.latent.dim)] * 2


def test_the_readme_example_runs(trained_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = (REPO / "README.md").read_text()
    block = re.search(r"<!-- api-example -->\s*```python\n(.*?)```", text, re.S)
    assert block is not None, "README: no ```python block after <!-- api-example -->"
    monkeypatch.chdir(tmp_path)
    code = block.group(1).replace('"RUN"', repr(str(trained_run)))
    scope: dict[str, object] = {}
    exec(compile(code, "README.md", "exec"), scope)
    assert (tmp_path / "out.bvh").is_file()


def test_characters_split_off_and_joined_again_walk_as_if_never_apart(run: mm.Run) -> None:
    """A character taken out of the batch, stepped on its own and joined back, and characters
    added between steps, make the frames they make in a batch that never changed."""
    lo, hi = run.speed_range
    starts = ["07_04@0.3", "07_12@0.5", "07_04@0.8"]
    ref = run.controller(starts=starts)
    ref.set_speed([lo + 0.2, None, hi - 0.2])
    ref.set_target([None, "07_04", None])
    crowd = run.controller(starts=starts)
    crowd.set_speed([lo + 0.2, None, hi - 0.2])
    crowd.set_target([None, "07_04", None])
    want = ref.run(40)
    got = crowd.run(10)
    alone = crowd.split([0])  # character 0 steps apart for 12 frames, the other two for 12
    assert (alone.batch, crowd.batch) == (1, 2)
    mine = [alone.step() for _ in range(12)]
    theirs = crowd.run(12)
    crowd.join(alone)  # now 1, 2, 0
    after = crowd.run(18)
    order = [1, 2, 0]
    for k in range(40):
        if k < 10:
            frame, rows = got[k], [0, 1, 2]
        elif k < 22:
            frame, rows = None, []
        else:
            frame, rows = after[k - 22], order
        if frame is not None:
            for i, b in enumerate(rows):
                np.testing.assert_allclose(frame.joints[i], want[k].joints[b], atol=1e-4)
                np.testing.assert_allclose(frame.speed[i], want[k].speed[b], atol=1e-5)
        else:
            np.testing.assert_allclose(mine[k - 10].joints[0], want[k].joints[0], atol=1e-4)
            np.testing.assert_allclose(theirs[k - 10].joints, want[k].joints[1:], atol=1e-4)
    labels = ref.commands()
    assert crowd.commands() == [labels[1], labels[2], labels[0]]


def test_added_characters_start_as_a_new_crowd_would_and_removed_ones_leave(run: mm.Run) -> None:
    crowd = run.controller(starts=["07_04@0.3"])
    crowd.run(15)
    fresh = run.controller(starts=["07_12@0.5"], positions=[[2.0, 0.0]])
    assert crowd.add(["07_12@0.5"], positions=[[2.0, 0.0]]) == [1]
    np.testing.assert_allclose(crowd.frame.root[1], fresh.frame.root[0])
    a, b = crowd.run(20), fresh.run(20)
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_allclose(fa.joints[1], fb.joints[0], atol=1e-4)
    crowd.remove(0)
    assert crowd.batch == 1
    np.testing.assert_allclose(crowd.step().joints[0], fresh.step().joints[0], atol=1e-4)
    crowd.remove([0])
    with pytest.raises(mm.MotionManifoldError, match="no characters"):
        crowd.step()
    crowd.add(["07_04"])
    assert crowd.step().batch == 1
    with pytest.raises(mm.MotionManifoldError, match="distinct characters"):
        crowd.split([0, 0])
    with pytest.raises(mm.MotionManifoldError, match="distinct characters"):
        crowd.remove(3)
    with pytest.raises(mm.MotionManifoldError, match="different default"):
        crowd.join(run.controller(starts=["07_04"], default="hold"))


def test_the_variance_is_the_decoders_and_lower_on_the_data(run: mm.Run) -> None:
    crowd = run.controller(starts=["07_04@0.3", "07_12"])
    v = crowd.step().variance
    assert v.shape == (2,) and np.all(v >= 0) and np.all(v <= run.prior_variance)
    far = run.controller(starts=[",".join(["50"] * run.ctx.latent.dim)]).frame.variance
    assert v[0] < 0.5 * run.prior_variance and far[0] == pytest.approx(run.prior_variance, rel=1e-6)
    assert list(run.trial_speeds) == list(run.trials)


def test_a_confined_crowd_keeps_its_variance_within_the_bound_and_joins_only_its_like(run: mm.Run) -> None:
    far = [[float(v) for v in run.ctx.latent.X.max(axis=0) * 3]]
    free, bound = (
        run.controller(starts=["07_04@0.3"], confine=0),
        run.controller(starts=["07_04@0.3"], confine=0.4),
    )
    free.set_target(far)
    bound.set_target(far)
    v_free = np.array([free.step().variance[0] for _ in range(40)])
    v_bound = np.array([bound.step().variance[0] for _ in range(40)])
    assert v_free.max() > 0.5 * run.prior_variance  # followed freely, the far point leaves the manifold
    assert v_bound.max() <= 0.4 * run.prior_variance * (1 + 1e-5)
    bound.add(["07_12"])  # added characters take the crowd's bound
    assert bound.driver.confine_limit == pytest.approx(0.4 * run.prior_variance)
    with pytest.raises(mm.MotionManifoldError, match="confine"):
        bound.join(run.controller(starts=["07_04"]))
    # by default the tracking recipe's bound, 0.45: a default crowd joins one that asks for it
    default = run.controller(starts=["07_04"])
    assert default.driver.confine_limit == pytest.approx(0.45 * run.prior_variance)
    default.join(run.controller(starts=["07_12"], confine=0.45))
    assert default.batch == 2
    with pytest.raises(mm.MotionManifoldError, match="confine must be in"):
        run.controller(starts=["07_04"], confine=1.5)
    with pytest.raises(mm.MotionManifoldError, match="confine must be a number"):
        run.controller(starts=["07_04"], confine="0.4")  # type: ignore[arg-type]


def test_a_gated_crowd_walks_as_an_ungated_one_and_joins_only_its_like(run: mm.Run) -> None:
    """pose_gate= and joint_gate= (control/gate.py): the tracking recipe's defaults are 1; the
    root's motion (its ground position, its heading) and the latent path are those without them
    (its height is a pose column, which the pose gate holds back with the rest of the body);
    crowds of different gates do not join; bad values are refused."""
    gated, free = (run.controller(starts=["07_12@0.3"], pose_gate=g) for g in (None, 0))
    assert gated.driver.pose_gate == 1.0 and free.driver.pose_gate == 0.0
    assert gated.driver.joint_gate == 1.0
    free = run.controller(starts=["07_12@0.3"], pose_gate=0, joint_gate=0)
    assert free.driver.joint_gate == 0.0
    gated.set_speed(1.5)
    free.set_speed(1.5)
    for _ in range(30):
        a, b = gated.step(), free.step()
        np.testing.assert_array_equal(a.root[:, [0, 2]], b.root[:, [0, 2]])
        np.testing.assert_array_equal(a.heading, b.heading)
        np.testing.assert_array_equal(a.latent, b.latent)
    gated.add(["07_04"])  # added characters take the crowd's gate
    assert gated.driver.pose_gate == 1.0
    with pytest.raises(mm.MotionManifoldError, match="gate"):
        gated.join(run.controller(starts=["07_04"], pose_gate=0.5))
    with pytest.raises(mm.MotionManifoldError, match="pose gate must be a number >= 0"):
        run.controller(starts=["07_04"], pose_gate=-1)
    with pytest.raises(mm.MotionManifoldError, match="pose_gate must be a number"):
        run.controller(starts=["07_04"], pose_gate="1")  # type: ignore[arg-type]
    with pytest.raises(mm.MotionManifoldError, match="gate"):
        gated.join(run.controller(starts=["07_04"], joint_gate=0))
    with pytest.raises(mm.MotionManifoldError, match="joint_gate must be a number"):
        run.controller(starts=["07_04"], joint_gate="1")  # type: ignore[arg-type]


def test_a_recording_keeps_what_was_stepped_and_bounds_it(run: mm.Run, tmp_path: Path) -> None:
    crowd = run.controller(starts=["07_04@0.3", "07_12@0.5"], positions=[[0.0, 0.0], [1.0, 2.0]])
    frames = frames_of(crowd, 300)
    full, last = mm.Recording(run), mm.Recording(run, limit=100)
    for f in frames:
        full.add(f, 1)
        last.add(f, 1)
    assert (len(full), len(last)) == (301, 100)
    want = run.to_motion(frames, 1)
    np.testing.assert_allclose(full.to_motion().joint_positions(), want.joint_positions(), atol=1e-4)
    tail = run.to_motion(frames[-100:], 1)
    np.testing.assert_allclose(last.to_motion().joint_positions(), tail.joint_positions(), atol=1e-4)
    path = last.write_bvh(tmp_path / "tail.bvh")
    assert read_bvh(path).n_frames == 100
    with pytest.raises(mm.MotionManifoldError, match="nothing recorded"):
        mm.Recording(run).to_motion()
    with pytest.raises(mm.MotionManifoldError, match="limit"):
        mm.Recording(run, limit=0)


def test_commands_for_some_characters_leave_the_others_alone(run: mm.Run) -> None:
    lo, hi = run.speed_range
    crowd = run.controller(starts=["07_04", "07_12", "07_04"])
    crowd.set_target("07_12", characters=[0, 2])
    crowd.set_speed(lo + 0.1, characters=1)
    labels = crowd.commands()
    assert labels[0] == labels[2] == "07_12" and labels[1].startswith("speed")
    crowd.set_speed([lo + 0.2, hi - 0.1], characters=[2, 0])
    assert crowd.commands()[1] == labels[1]
    f = crowd.step()
    np.testing.assert_allclose(f.commanded, [hi - 0.1, lo + 0.1, lo + 0.2])
    with pytest.raises(mm.MotionManifoldError, match="2 values for 1 characters"):
        crowd.set_speed([1.0, 1.1], characters=[0])
    with pytest.raises(mm.MotionManifoldError, match="distinct characters"):
        crowd.set_target("07_04", characters=5)


def test_set_turn_and_set_heading_steer_towards_a_goal(turning_run: Path) -> None:
    run = mm.load(turning_run)
    crowd = run.controller(starts=["16_16@0.3", "16_21@0.3"], headings=[0.0, 1.0])
    crowd.set_turn(90, speed=1.2)
    goal = crowd.driver.goal
    assert goal == pytest.approx([np.pi / 2, 1.0 + np.pi / 2])
    assert crowd.commanded_headings() == pytest.approx([90.0, np.degrees(1.0) + 90.0])
    assert crowd.commands() == ["speed=1.2,turn=90"] * 2
    crowd.set_heading([-45, None], characters=[0, 1])
    assert crowd.driver.goal[0] == pytest.approx(-np.pi / 4) and np.isnan(crowd.driver.goal[1])
    assert crowd.commanded_headings()[0] == pytest.approx(-45.0) and np.isnan(crowd.commanded_headings()[1])
    crowd.set_heading(270, characters=0)  # wrapped to [-180, 180)
    assert crowd.commanded_headings()[0] == pytest.approx(-90.0)
    crowd.set_heading(-45, characters=0)
    # no speed given: the speed commanded before (1.2) stays
    assert crowd.commanded()[0] == pytest.approx(1.2)
    frames = frames_of(crowd, 30)
    assert all(np.isfinite(f.root).all() for f in frames)
    # the frame's heading is the driver's (one integral of the decoded yaw rate)
    assert frames[-1].heading[0] == pytest.approx(crowd.driver.heading[0], abs=1e-6)
    for bad, words in [
        (lambda: crowd.set_turn("left"), "not an angle in degrees"),
        (lambda: crowd.set_turn(720), "at most one full turn"),
        (lambda: crowd.set_heading(10, speed=-1), "not a positive speed"),
        (lambda: crowd.set_heading(10, speed=99), "outside the trials' speeds"),
        (lambda: crowd.set_turn([1, 2, 3]), "3 values for 2 characters"),
    ]:
        with pytest.raises(mm.MotionManifoldError, match=words):
            bad()


def test_heading_control_is_refused_where_no_trial_turns(run: mm.Run) -> None:
    crowd = run.controller(starts=["07_04@0.3"])
    with pytest.raises(mm.MotionManifoldError, match="no training trial turns"):
        crowd.set_turn(90)


def test_stop_comes_to_a_stand_and_is_refused_without_stopping_trials(
    stopping_run: Path, turning_run: Path
) -> None:
    stopping = mm.load(stopping_run)
    crowd = stopping.controller(starts=["16_16@0.3", "16_16@0.5"])
    crowd.stop(characters=1)
    assert crowd.commands() == ["", "stop"] and crowd.commanded()[1] == 0.0
    frames = frames_of(crowd, 20)
    assert all(np.isfinite(f.root).all() for f in frames)
    # a stopped character has no speed to keep: a turn must say how fast it walks on
    with pytest.raises(mm.MotionManifoldError, match=r"character 1 has stopped; give a 'speed'"):
        crowd.set_heading(90, characters=1)
    # a ramp out of a stop starts from the speed walked (within the trials'), not from 0 m/s
    lo, hi = stopping.speed_range
    crowd.set_speed(hi, over=1.0, characters=1)
    start = crowd.driver.commanded_speed(1)
    assert lo <= start <= hi and crowd.commands()[1].startswith("speed=") and ".." in crowd.commands()[1]
    with pytest.raises(mm.MotionManifoldError, match="no training trial stops"):
        mm.load(turning_run).controller(starts=["16_16@0.3"]).stop()
