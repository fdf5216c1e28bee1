"""Speed as a control: a commanded forward speed (m/s) -> control states, beyond the paper.

The training trials walk at a few discrete speeds (subject 07: 12 trials, 0.91-1.91 m/s). A speed
between two of them is reached by blending: the control states are the weighted mean of the two
bracketing trials' control windows (each aligned, as a trial target's track is, to its row nearest
the character's state), weighted by where the speed lies between the two trials' speeds. The
network then walks at roughly, not exactly, that speed: steering by a trial alone settles within
10% of it, and a blend is only as exact as the network's response to it. So the blend is driven by
a governor, an integral controller on the speed the character actually walks: the decoded forward
root velocity averaged over the trailing ``window`` seconds (about a stride, which averages out the
within-stride oscillation). The governor moves the speed at which the blend is evaluated until
the walked speed meets the command; it is clamped to the trials' range (to a margin beyond it with
``extrapolate``), so it cannot wind up past what the tracks can give.

What the governor drives is not a continuum. Held at a fixed blend (``feedback=False``), the
network settles onto one of a few gaits, each near a trial's, and a small change of the blend
jumps it from one to the next: on subject 07's tracking model, blends 0.01 m/s apart walk at
1.11 and 1.35 m/s, and the walked speed is not even monotone in the blend
(``benchmarks/bench_speed.py RUN --map`` measures the map). An integral controller
on such a staircase settles only where a step happens to meet the command; elsewhere it swings
between the two gaits around it (about +-0.15 m/s with a 2-s period). ``warp`` adds what the
staircase lacks, a continuous fine control, by time-warping the latent path: each new state
moves ``rate`` times DYN's step from the last one (x_t + rate (x_pred - x_t), along the gait
cycle, a first-order warp), and the root moves ``rate`` times the decoded root motion, so the
character walks its gait ``rate`` times faster or slower, stride kept and cadence scaled. The
rate is the command over the speed walked in the network's own time (the unwarped decoded root
velocity over the window), clamped to 1 +- ``warp``; the governor then integrates only the part
of that speed's error beyond half the warp's reach, so once a gait is within it the blend stops
moving and the gait is kept, instead of being swapped for its neighbour and back.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from ..errors import MotionManifoldError

Array = NDArray[np.float64]


BLENDS = ("states", "projections", "nearest")


@dataclass(frozen=True)
class SpeedConfig:
    gain: float = 0.8  # governor's integral gain (1/s): the blend speed moves gain x error per second
    window: float = 1.0  # seconds of decoded forward velocity the walked speed is averaged over
    feedback: bool = True  # False: the blend alone (open loop), for comparison
    extrapolate: bool = False  # accept commands outside the trials' range (blend weights beyond 0..1)
    margin: float = 0.25  # how far beyond the trials' range (fraction of it) the governor may go
    # how the two trials' windows are aligned: "nearest" (each at its row nearest the character's
    # state, the tracking recipe's rule), "phase" (the second at the gait phase of the first's
    # row) or, beyond the paper, "trail" (each at its row r whose pair of states (r - lag, r)
    # lies nearest the character's states ``trail`` seconds ago and now). Why: a blend's path
    # lies between the two trials' paths, and where it passes near a trial's path at another
    # gait phase the nearest row jumps there and back, and the window with it. Measured on
    # subject 07 (07_12 held at 1.05 m/s under "nearest"): one trial's row stood still for 10
    # frames of every 74-frame stride and then jumped 0.2 of a cycle ahead while the other's
    # went back 0.1, and the character limped, one leg's swing halted halfway (stride 0.87 m
    # at 144 steps a minute by the bench's measure, against 1.39 m at 91). The state a tenth
    # of a second ago tells the direction the path runs, which the nearest row alone does not.
    # bench_speed.py RUN07 --align trail against nearest (lags of 3, 5, 6, 7 and 9 frames at 60
    # fps: 0.05-0.15 s): stride and cadence within 10% 38/38 for 3-7 frames (36/38 for 9 and
    # for nearest), settled within 1.5 s 35-37/38 (36), skating 0.660-0.683 (0.689), ramps
    # 0.083-0.099 m/s (0.077-0.094); on subject 16 (bench_turning.py) mixed (README, "The
    # aligned pair")
    align: str = "trail"
    # seconds between the two states "trail" matches (rounded to frames, at most the control
    # window's length less one and the latent span's)
    trail: float = 0.1
    # how a followed trial's control window is aligned under the tracking recipe, beyond the
    # paper (the paper's recipe advances its window one row a step): "nearest", the row nearest
    # the character's state (the rule of the recipe's training), or "trail", the row whose pair
    # of states ``trail`` apart lies nearest the character's then and now, as for a speed's
    # windows. On subject 07 (bench_steering.py RUN07, held target control, every ordered pair)
    # "nearest" let a character's window loop within a stride where the paths of two trials
    # cross: settled within 1.5 s 87.1% of pairs, stride and cadence within 15% 82.6%, 3,953
    # frames confined; "trail" 99.2%, 99.2%, 256 (README, "The aligned pair")
    track_align: str = "trail"
    # what is blended: the latent "states" of the two windows (then embedded, as any control
    # states), their Psi input "projections" (no decoding: cheaper, not the same function), or
    # "nearest": no blend, the window of the trial nearer the blend speed alone (its states lie
    # on that trial's path, where a mean of two trials' states lies between the paths); the warp
    # then covers the speed between the two trials. "nearest" with the confidence bound
    # (SynthesisConfig.confine) against "states" alone, subject 07's 38 held speeds
    # (bench_speed.py): settled within 1.5 s 37/38 against 30/38, locked foot skating within the
    # real trials' most 34/38 against 26/38, no frame off the manifold against 332, ramps' RMS
    # 0.105 against 0.095 m/s (the README's "Between the trials"). "projections" against
    # "nearest" on the default manifold, both confined (bench_speed.py --blend projections --also
    # blend=nearest): stride and cadence within 10% 35/38 against 27/38, settled 36/38 against
    # 34/38, jerk 2,493 against 2,737 m/s^3, ramps 0.077-0.098 against 0.092-0.101 m/s, locked
    # skating within the real trials' most 34/38 against 36/38; on subject 16 (bench_turning.py)
    # turn durations in range 5/6 against 4/6, the rest within a turn or 0.1 s. Both on two
    # smoothed-manifold models: the gait tied (36/38), settled 29 against 33
    blend: str = "projections"
    # "nearest" only: a character keeps the trial it follows while the blend speed is within this
    # fraction of that trial's speed (hysteresis; the warp covers the difference), instead of
    # changing trials at every midpoint between two trials' speeds; 0 is off. On subject 07
    # (bench_speed.py --blend nearest --also stay=0.1) the ramps' lagged RMS 0.087-0.092 against
    # 0.081-0.103 m/s and stride and cadence within 10% at 38 of 38 held speeds against 32, but
    # the locked feet within the real trials' most at 31 against 35 and settling within 1.5 s 32
    # against 33: a trade, hence off (README, "Between the trials")
    stay: float = 0.0
    # beyond the paper: a command between two trials further apart than the warp covers from
    # either side (subject 16: no straight trial between the 1.70 m/s walk and the 2.67 m/s jog)
    # follows the trial nearer the command (by ratio) alone, warped, instead of the one nearer
    # the governor's blend speed (under "nearest": there the blend speed swings about the
    # midpoint, and the character changed between a walk and a jog every 0.5 s at 2.2 m/s, the
    # jog's largest joint move 0.67 m in a frame, the real trials' most 0.12) or the two trials'
    # blend (under "states" and "projections": a mean of a walk's and a jog's windows). False:
    # the blend speed's, always
    gap: bool = True
    # like SynthesisConfig.track_gain for a trial: each new state moves this fraction of the way
    # to the blend of the two windows' next rows (0: DYN alone)
    pull: float = 0.0
    # a pull that works only where the governor cannot: while the blend is held at the top of the
    # range (the fastest trial alone) and the character is still slower than commanded, each new
    # state moves up to this fraction of the way to the fastest trial's next row, in proportion to
    # the shortfall (full from 10% of the command). Subject 16's 4 m/s runs otherwise settle near
    # 3.2 m/s; benchmarks/bench_turning.py
    top_pull: float = 0.0
    # beyond the paper: a speed-commanded character held at the top of the governor's range (the
    # fastest trial alone) and still slower than commanded has its root's steps lengthened, up
    # to 1 + top_stride times (an integral of the shortfall, SpeedConfig.gain per second), its
    # gait's time left to the warp. There the GP mean blurs the fastest trial with the slower
    # ones beside it, and nothing faster is left to blend: subject 16's 4.1 m/s run, held, ran
    # 3.62 m/s at the real cadence (180 steps a minute, the warp at its 1.15) on strides of
    # 2.42 m against the trial's 2.75 (a wider time warp there would play the run faster than the
    # real one: 3.82 m/s at a warp of 1.3, the cadence 30% up). With 0.2, 4.03 m/s on 2.62-2.70 m
    # strides at 180-185 steps a minute, held styles within 10% 43 of 44 against 42; on subject
    # 07 the same figures but the fastest command's (bench_speed.py --also top_stride=0,
    # bench_turning.py --top-stride 0); 0 is off
    top_stride: float = 0.2
    # time warp (see the module): the most a speed-commanded character's gait is played faster or
    # slower than DYN steps it (0.15: 0.85-1.15 times); 0 is off. Characters under a pull do not
    # warp. benchmarks/bench_speed.py --warp and bench_turning.py --warp measure it
    warp: float = 0.15
    # seconds of unwarped forward velocity the warp's rate (and under a warp the governor) goes
    # by: a fifth of a step, so that the rate follows the gait's own speed changes within a step
    # or two instead of lagging them. On subject 07 (bench_speed.py --warp-window) held speeds
    # settle within 1.5 s for 37/38 commands against 31/38 with 0.5 s (about a step), and the
    # within-step speed modulation stays within the real trials' (median 0.11; 0.14 with 0.5 s)
    warp_window: float = 0.1
    # the same warp for a character that follows a trial's track (not a stop) under the tracking
    # recipe (the paper's follows tracks as the paper does): the rate is the trial's speed over the
    # speed walked in the network's own time, within 1 +- track_warp, so that "walk like 07_12"
    # keeps 07_12's speed; 0 is off (beyond the paper; bench_steering.py --track-warp,
    # bench_turning.py --track-warp). 0.25 rather than the speed warp's 0.15: DYN walks some
    # trials' tracks faster than the trials (subject 16's jogging turns by up to 20%), and held
    # there subject 16's styles keep their speed for 41 / 41 of 44 (two models) against 40 / 39,
    # the rest of bench_turning unchanged; on subject 07 the held targets' stride and cadence
    # within 15% 87.9% of pairs against 84.8%, the paper's transition 179 kept against 175, its
    # max r_q within 60 frames 0.402 against 0.411 (README, "The track warp")
    track_warp: float = 0.25
    # a stalled gait restarted: a speed-commanded character whose latent path stands still (the
    # warp's frozen test, LatentSpan) moves this fraction of the way to the next row of the lead
    # one of the two trials it blends (their blend can be a fixed point) until it walks again; 0
    # is off. Without it the gait stops for up to a second at a time while its root glides on
    # (bench_speed.py --stall-pull). Not for a followed straight trial: there the same pull to the
    # track's next row settled held control within 1.5 s for 81.8% of pairs against 98.5% without
    # (and 90.2% against 92.4% on a later model, labelled q 58.0% against 64.9%); but for a
    # followed trial that turns or veers (subject 16), whose short track loops from its end to its
    # start: there a held character stalled on one row and glided (16_52 at 1.84 m/s, -28%) or
    # shuttled between the straight rows at the track's ends; it is pulled on along the track, a
    # row further each stalled step (held styles within 10%: 40 and 39 of 44 on two models against
    # 30 and 33; bench_turning.py)
    stall_pull: float = 0.5
    # seconds over which a speed-commanded gait that stays stalled has its stall pull raised from
    # stall_pull to 1, by (1 - stall_pull) / (stall_ramp x fps) each stalled step from the first
    # (its state then the lead trial's next row: the data played until the gait walks again); 0:
    # stall_pull always (and none where stall_pull is 0). Beyond the paper. On
    # subject 07 two held speeds shuffled on a stalled gait under stall_pull alone (07_04 at 0.95
    # m/s and 07_12 at 1.05, where the state circled between two points for 18 s, its root
    # gliding on at the command): stride 0.83 and 0.72 m at 138 and 176 steps/min, skating 0.97
    # and 0.64; with the ramp 07_04 walks 1.41 m strides at 81, skating 0.45, and 07_12 0.87 m
    # at 144. Over the 38 held speeds with 1 s: stride and cadence within 10% for 36 against 35,
    # the locked feet within the real trials' most skating 38 against 35, unlocked at most 0.845
    # against 0.972 (0.5 s: 35 and 37 of 38). On subject 16 (held straight trials are held as
    # speeds there) held styles 41 of 44 against 42 (16_32 at +10.6% against +8.9%), the
    # sequence's jog skating 0.67 against 0.80; bench_speed.py --also stall_ramp=0
    stall_ramp: float = 1.0
    # the same warp for a character under default control ("own": the network's own gait, under
    # the tracking recipe), towards the speed of the gait it last followed: its start trial's,
    # the trial or speed it was last commanded (Driver.kept_speed), within 1 +- own_warp; 0 is
    # off. Beyond the paper, which leaves default control to the network: on subject 07
    # (bench_steering.py --own-warp 0 for the network alone) the start trial's speed is kept
    # within 10% for 12/12 trials against 8/12 (slope 0.88 against 0.42), a released target's
    # for 100% of the 132 pairs against 59%
    own_warp: float = 0.15
    # the data's pace (control/pace.py), beyond the paper: every warped character's latent step
    # (speed, track and own warps) is rescaled by (data's step length there / DYN's) ** pace,
    # within 0.5-2, before the warp's rate; 0 is off. A speed-commanded character at the top of
    # the governor's range that the rate cannot bring up to its command is not slowed by it
    # (speed before pace). bench_speed.py --also pace=1 and bench_steering.py --pace 1 measure
    # it: on subject 07 a better gait (held trials' stride and cadence within 15% for 41.7% of
    # pairs against 16.7%) for less steering (own-gait slope 0.72 against 0.88, diagonal mass
    # 0.21 against 0.36), hence off
    pace: float = 0.0
    # the data's cadence (control/cadence.py), beyond the paper: the integral gain (1/s) of a
    # governor that rescales every warped character's latent step (speed, track and own warps)
    # so that its gait phase goes round at the training trials' stride rate at the speed it
    # walks: 0.5-2 times DYN's step, before the warp's rate; 0 is off. Not under default control,
    # not on the way to a new gait, and, as with the pace, not for a speed command short at the
    # top of the range. On subject 07 stride and cadence within 10% for 34 of 38 held speeds
    # against 11 of 38 (bench_speed.py --also cadence=0; README, Benchmarks)
    cadence: float = 1.0
    cadence_window: float = 1.0  # seconds of gait phase the cadence governor's stride rate is over
    # beyond the paper: a new speed command that jumps more than this ratio (1 + reset_beyond,
    # either way) from the speed the governor's integral belongs to (where it last started, or
    # as far as a ramp has taken it since), or one that changes gait (across SpeedConfig.gap's
    # gap: walk <-> run, a ramp's end too),
    # starts the integral from 0 again, as a first speed command does (SpeedGovernor.command).
    # The offset it held belonged to the gait it leaves: run -> walk on subject 16 (3 -> 1 m/s)
    # carried a run's +0.35 m/s into the walk, which followed the 1.29 m/s trial slowed at the
    # warp's limit and walked 5-13% fast for 2.4 s, the error within the band the integral leaves
    # to the warp (bench_turning.py --reset-beyond 0). Small changes (a joystick's) keep the
    # integral until they add up; within a gait a ramp carries it along. 0: never
    reset_beyond: float = 0.15

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain >= 0):
            raise MotionManifoldError(f"speed governor gain must be >= 0, got {self.gain}")
        if not (math.isfinite(self.window) and self.window > 0):
            raise MotionManifoldError(f"speed window must be > 0 s, got {self.window}")
        if self.blend not in BLENDS:
            raise MotionManifoldError(f"speed blend must be one of {', '.join(BLENDS)}, got {self.blend!r}")
        if not (math.isfinite(self.stay) and 0.0 <= self.stay < 0.5):
            raise MotionManifoldError(f"speed stay must be in [0, 0.5), got {self.stay}")
        if self.stay > 0 and self.blend != "nearest":
            raise MotionManifoldError(
                f"speed stay (--stay) needs the nearest blend (--blend nearest), got blend {self.blend!r}"
            )
        if not 0.0 <= self.pull <= 1.0:
            raise MotionManifoldError(f"speed pull must be in [0, 1], got {self.pull}")
        if not 0.0 <= self.top_pull <= 1.0:
            raise MotionManifoldError(f"speed top pull must be in [0, 1], got {self.top_pull}")
        if not 0.0 <= self.stall_pull <= 1.0:
            raise MotionManifoldError(f"speed stall pull must be in [0, 1], got {self.stall_pull}")
        if not (math.isfinite(self.stall_ramp) and self.stall_ramp >= 0):
            raise MotionManifoldError(f"speed stall ramp must be >= 0 s, got {self.stall_ramp}")
        if not (math.isfinite(self.pace) and 0.0 <= self.pace <= 1.0):
            raise MotionManifoldError(f"speed pace (--pace) must be in [0, 1], got {self.pace:g}")
        if not (math.isfinite(self.cadence) and 0.0 <= self.cadence <= 100.0):
            raise MotionManifoldError(
                f"cadence gain (--cadence) must be in [0, 100] 1/s, got {self.cadence:g}"
            )
        if not (math.isfinite(self.cadence_window) and self.cadence_window > 0):
            raise MotionManifoldError(f"cadence window must be > 0 s, got {self.cadence_window:g}")
        if not (math.isfinite(self.warp_window) and self.warp_window > 0):
            raise MotionManifoldError(f"speed warp window must be > 0 s, got {self.warp_window}")
        for what, flag, reach in (
            ("track", "track-warp", self.track_warp),
            ("speed", "warp", self.warp),
            ("own", "own-warp", self.own_warp),
        ):
            if not (math.isfinite(reach) and 0.0 <= reach < 0.5):
                raise MotionManifoldError(f"{what} warp (--{flag}) must be in [0, 0.5), got {reach}")
        if not (math.isfinite(self.top_stride) and 0.0 <= self.top_stride < 0.5):
            raise MotionManifoldError(f"top stride (--top-stride) must be in [0, 0.5), got {self.top_stride}")
        if self.align not in ("nearest", "phase", "trail"):
            raise MotionManifoldError(
                f"speed alignment (--align) must be nearest, phase or trail, got {self.align!r}"
            )
        if self.track_align not in ("nearest", "trail"):
            raise MotionManifoldError(
                f"track alignment (--track-align) must be nearest or trail, got {self.track_align!r}"
            )
        if not (math.isfinite(self.trail) and self.trail > 0):
            raise MotionManifoldError(f"speed trail must be > 0 seconds, got {self.trail}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise MotionManifoldError(f"speed margin must be >= 0, got {self.margin}")
        if not (math.isfinite(self.reset_beyond) and self.reset_beyond >= 0):
            raise MotionManifoldError(f"speed reset_beyond must be >= 0, got {self.reset_beyond}")


@dataclass(frozen=True)
class SpeedTarget:
    """A commanded speed: ``start`` m/s at the command's first frame, ramping linearly to ``end``
    over ``ramp`` frames and held there (``ramp`` 0: ``end`` at once)."""

    start: float
    end: float
    ramp: int = 0

    def __post_init__(self) -> None:
        for v in (self.start, self.end):
            if not (math.isfinite(v) and v > 0):
                raise MotionManifoldError(f"a commanded speed must be a positive number of m/s, got {v}")
        if self.ramp < 0:
            raise MotionManifoldError(f"a speed ramp must last >= 0 frames, got {self.ramp}")

    @classmethod
    def hold(cls, speed: float) -> SpeedTarget:
        return cls(speed, speed)

    def at(self, k: int) -> float:
        """The commanded speed k frames after the command started."""
        if self.ramp == 0 or k >= self.ramp:
            return self.end
        return self.start + (self.end - self.start) * max(k, 0) / self.ramp

    @property
    def spec(self) -> str:
        """As written on the command line (``speed=1.4`` or ``speed=1..1.8``, the ramp as +COUNT)."""
        if self.start == self.end:
            return f"speed={round(self.end, 3):g}"
        return f"speed={round(self.start, 3):g}..{round(self.end, 3):g}"


def parse_speed(text: str, count: int | None, what: str) -> SpeedTarget:
    """``speed=1.43`` or ``speed=1.0..1.8`` (then ``count`` is the ramp's length in frames)."""
    body = text.partition("=")[2]
    lo, dots, hi = body.partition("..")
    try:
        a = float(lo)
        b = float(hi) if dots else a
    except ValueError:
        raise MotionManifoldError(f"{what}: expected speed=M/S or speed=FROM..TO, got {text!r}") from None
    if dots and count is None:
        raise MotionManifoldError(f"{what}: a speed ramp needs its length, e.g. {text}+240 (frames)")
    return SpeedTarget(a, b, count if dots and count is not None else 0)


@dataclass(frozen=True)
class SpeedMap:
    """The control tracks' speeds (m/s), ascending, and which track each is: a speed -> the two
    tracks that bracket it and the blend weight of the faster one."""

    speeds: tuple[float, ...]
    tracks: tuple[int, ...]

    @classmethod
    def of(cls, speeds: Sequence[float], tracks: Sequence[int] | None = None) -> SpeedMap:
        """From the speeds of tracks ``tracks`` (default: track i has ``speeds[i]``)."""
        ids = list(range(len(speeds))) if tracks is None else [int(t) for t in tracks]
        if len(ids) != len(speeds):
            raise MotionManifoldError("a speed map needs one track per speed")
        if len(speeds) < 2:
            raise MotionManifoldError("speed control needs at least two trials of different speeds")
        order = np.argsort(np.asarray(speeds, dtype=np.float64), kind="stable")
        s = tuple(float(speeds[i]) for i in order)
        if s[-1] - s[0] <= 0:
            raise MotionManifoldError("speed control needs trials of different speeds")
        return cls(s, tuple(ids[i] for i in order))

    @property
    def low(self) -> float:
        return self.speeds[0]

    @property
    def high(self) -> float:
        return self.speeds[-1]

    def check(self, speed: float, what: str, extrapolate: bool) -> None:
        """Refuse a command outside the trials' range unless extrapolating."""
        if not extrapolate and not (self.low <= speed <= self.high):
            raise MotionManifoldError(
                f"{what}: {speed:g} m/s is outside the trials' speeds {self.low:.2f}-{self.high:.2f} m/s "
                "(--extrapolate to try anyway)"
            )

    def _upper(self, speed: Array) -> NDArray[np.intp]:
        """The index (into ``speeds``) of the faster of the two trials that bracket each speed (the
        end pair's beyond the range)."""
        return np.clip(np.searchsorted(self.speeds, speed, side="right"), 1, len(self.speeds) - 1)

    def bracket(self, speed: Array) -> tuple[NDArray[np.int64], NDArray[np.int64], Array]:
        """For each speed (B,): the slower and faster bracketing tracks and the faster one's weight
        (in [0, 1] inside the range; beyond it, the end pair's weight extrapolated linearly)."""
        s = np.asarray(self.speeds)
        v = np.asarray(speed, dtype=np.float64)
        hi = self._upper(v)
        lo = hi - 1
        # equal speeds of two trials: weight 0, the slower one
        span = s[hi] - s[lo]
        w = np.where(span > 0, (v - s[lo]) / np.where(span > 0, span, 1.0), 0.0)
        t = np.asarray(self.tracks)
        return t[lo], t[hi], w

    def gait(self, speed: float, reach: float) -> int:
        """Which gait a speed is of: the number of gaps (as :meth:`across_gap`'s, two neighbouring
        trials further apart than a warp of +-``reach`` covers) whose middle by ratio lies below
        it. On subject 16, 0 for the walks, 1 for the jogs and runs; on subject 07 always 0."""
        s = np.asarray(self.speeds)
        slow, fast = s[:-1], s[1:]
        wide = (1.0 + reach) * slow < (1.0 - reach) * fast
        return int(np.count_nonzero(wide & (slow * fast < speed * speed)))

    def across_gap(self, speed: Array, reach: float) -> tuple[NDArray[np.bool_], Array]:
        """For each speed (B,): whether it lies between two trials further apart than a time warp
        of +-``reach`` covers from either side ((1 + reach) slower < (1 - reach) faster), and
        there the weight (0 or 1) of the faster one: 1 where it is the nearer by ratio."""
        s = np.asarray(self.speeds)
        v = np.asarray(speed, dtype=np.float64)
        hi = self._upper(v)
        slow, fast = s[hi - 1], s[hi]
        wide = (slow < v) & (v < fast) & ((1.0 + reach) * slow < (1.0 - reach) * fast)
        return wide, np.where(fast * slow < v * v, 1.0, 0.0)  # fast / v < v / slow


class WalkedSpeed:
    """Each character's forward speed over a trailing window: the mean of the decoded forward root
    velocity of its last ``length`` frames."""

    def __init__(self, batch: int, length: int) -> None:
        if length < 1:
            raise MotionManifoldError(f"a speed window needs >= 1 frame, got {length}")
        self.length = length
        self._walked = np.zeros((length, batch))
        self._sum = np.zeros(batch)
        self._slot = 0
        self._count = np.zeros(batch, dtype=np.int64)  # frames in each window (up to its length)
        self._counted = False  # whether every window holds a frame (the mean is a plain division)
        self._mean: Array | None = None  # the mean at the last frame, made when first asked for

    def observe(self, forward: Array) -> None:
        """One frame's forward root velocity (B,) in m/s, for every character."""
        self._sum += forward - self._walked[self._slot]
        self._walked[self._slot] = forward
        self._slot = (self._slot + 1) % self.length
        self._count = np.minimum(self._count + 1, self.length)
        self._counted, self._mean = True, None
        if self._slot == 0:  # once a window, the exact sum: the running one gathers rounding
            self._sum = self._walked.sum(axis=0)

    def mean(self) -> Array:
        """(B,) m/s; NaN before a character's first frame. Made once a frame (the driver and the
        API both ask for it): the array is shared until the next frame, to be read, not written."""
        if self._mean is None:
            if self._counted:
                self._mean = self._sum / self._count
            else:  # a division where counted (np.errstate, a context manager, costs 10 us)
                self._mean = np.full(self._sum.shape, np.nan)
                np.divide(self._sum, self._count, out=self._mean, where=self._count > 0)
        return self._mean

    def full(self) -> NDArray[np.bool_]:
        """(B,) whether each character's window holds ``length`` frames."""
        return np.asarray(self._count >= self.length, dtype=np.bool_)

    def take(self, index: NDArray[np.int64]) -> WalkedSpeed:
        """The windows of these characters (copied)."""
        out = WalkedSpeed(len(index), self.length)
        out._walked, out._sum = self._walked[:, index].copy(), self._sum[index].copy()
        out._slot, out._count, out._counted = self._slot, self._count[index].copy(), self._counted
        return out

    def extend(self, other: WalkedSpeed) -> None:
        """Append ``other``'s characters, their windows rotated onto this one's slot."""
        if other.length != self.length:
            raise MotionManifoldError("extend: speed windows of different lengths")
        theirs = np.roll(other._walked, self._slot - other._slot, axis=0)
        self._walked = np.concatenate([self._walked, theirs], axis=1)
        self._sum = np.concatenate([self._sum, other._sum])
        self._count = np.concatenate([self._count, other._count])
        self._counted, self._mean = self._counted and other._counted, None


def warp_rate(command: Array, walked: Array, reach: float) -> Array:
    """The time warp's rate: ``command`` / ``walked`` (m/s, both (B,)) within 1 +- ``reach``; 1
    where the walked speed is not known or not positive, the command is NaN (no speed to keep),
    or ``reach`` is 0."""
    command = np.asarray(command, dtype=np.float64)
    if reach == 0:
        return np.ones_like(command)
    walked = np.asarray(walked, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(np.isfinite(walked) & (walked > 0), command / walked, 1.0)
    return np.asarray(np.clip(np.nan_to_num(r, nan=1.0), 1.0 - reach, 1.0 + reach), dtype=np.float64)


class LatentSpan:
    """Each character's latent states of the last ``length`` frames: how far it moved over them
    tells a gait (which covers a good part of its cycle in a quarter second) from a frozen pose
    (which stays, or jitters on the spot: its frame-to-frame steps need not be small)."""

    def __init__(self, x: Array, length: int) -> None:
        """``x`` (B, d): the states now, as if held for ``length`` frames; or (B, n, d): each
        character's n latest states (its start history), the oldest held where n <= ``length``."""
        if length < 1:
            raise MotionManifoldError(f"a latent span needs >= 1 frame, got {length}")
        x = np.asarray(x, dtype=np.float64)
        trail = x[:, None] if x.ndim == 2 else x
        trail = trail[:, -(length + 1) :]
        pad = np.repeat(trail[:, :1], length + 1 - trail.shape[1], axis=1)
        self._trail = np.concatenate([pad, trail], axis=1).transpose(1, 0, 2).copy()
        self._slot = 0  # where the oldest state is

    def observe(self, x: Array) -> None:
        """One frame's states (B, d)."""
        self._trail[self._slot] = x
        self._slot = (self._slot + 1) % len(self._trail)

    def ago(self, lag: int) -> Array:
        """(B, d) the states ``lag`` frames before the latest (0 <= lag <= length)."""
        if not 0 <= lag < len(self._trail):
            raise MotionManifoldError(
                f"a latent span of {len(self._trail) - 1} frames has no state {lag} ago"
            )
        return np.asarray(self._trail[(self._slot - 1 - lag) % len(self._trail)], dtype=np.float64)

    def moved(self) -> Array:
        """(B,) the distance from each state ``length`` frames ago to the latest."""
        oldest = len(self._trail) - 1
        return np.asarray(np.linalg.norm(self.ago(0) - self.ago(oldest), axis=1), dtype=np.float64)

    def take(self, index: NDArray[np.int64]) -> LatentSpan:
        out = copy.copy(self)
        out._trail = self._trail[:, index].copy()
        return out

    def extend(self, other: LatentSpan) -> None:
        if len(other._trail) != len(self._trail):
            raise MotionManifoldError("extend: latent spans of different lengths")
        theirs = np.roll(other._trail, self._slot - other._slot, axis=0)
        self._trail = np.concatenate([self._trail, theirs], axis=1)


def span_moved(X: Array, bounds: Sequence[int], length: int) -> float:
    """The median distance the training trials' latent path covers in ``length`` frames."""
    moved = [
        np.linalg.norm(X[lo + length : hi] - X[lo : hi - length], axis=1)
        for lo, hi in pairwise(bounds)
        if hi - lo > length
    ]
    if not moved:
        raise MotionManifoldError(f"no training trial is longer than {length} frames")
    return float(np.median(np.concatenate(moved)))


class SpeedGovernor:
    """Per character, the integral state of the blend speed (see the module)."""

    def __init__(self, batch: int, fps: float, cfg: SpeedConfig, speed_map: SpeedMap) -> None:
        self.cfg = cfg
        self.fps = fps
        self.offset = np.zeros(batch)  # blend speed - command, the integral state
        # SpeedConfig.top_stride: held at the top bound, where the blend's integral stops, the
        # integral of the relative shortfall that lengthens the root's steps (0 below the top)
        self.boost = np.zeros(batch)
        # the commanded speed each character's integral belongs to (SpeedConfig.reset_beyond): the
        # speed at which it last started from 0, or a ramp's end since; NaN: none
        self.started_at = np.full(batch, np.nan)
        self.speeds = speed_map
        lo, hi = speed_map.low, speed_map.high
        reach = cfg.margin * (hi - lo) if cfg.extrapolate else 0.0
        self.bounds = (lo - reach, hi + reach)

    def take(self, index: NDArray[np.int64]) -> SpeedGovernor:
        """The integral states of these characters (copied)."""
        out = copy.copy(self)
        out.offset, out.started_at = self.offset[index].copy(), self.started_at[index].copy()
        out.boost = self.boost[index].copy()
        return out

    def extend(self, other: SpeedGovernor) -> None:
        self.offset = np.concatenate([self.offset, other.offset])
        self.boost = np.concatenate([self.boost, other.boost])
        self.started_at = np.concatenate([self.started_at, other.started_at])

    def reset(self, chars: NDArray[np.int64]) -> None:
        """The integral of these characters starts from 0 (its last start by a command is kept)."""
        self.offset[chars] = 0.0
        self.boost[chars] = 0.0

    def command(self, b: int, start: float, end: float, fresh: bool, reached: float = math.nan) -> bool:
        """A new speed command for character ``b`` from ``start`` to ``end`` m/s (equal for a held
        speed; a ramp's ends otherwise); ``fresh``: after another kind of control (or none);
        ``reached``: where the command it replaces was a ramp, the speed that ramp had reached (the
        integral followed it that far), else NaN. Whether the integral starts from 0
        (SpeedConfig.reset_beyond): where ``fresh``; where the command jumps, its start more than
        reset_beyond either way from the speed the integral belongs to (against that speed, not
        the last command's, so that a slider moved in small steps resets it once the steps add up,
        down as well as up); and where it changes gait (its end across a gap the warp cannot
        bridge from that speed, SpeedMap.gait: subject 16's walk <-> run), a ramp as well as a
        held speed. Within a gait the integral follows a ramp, and belongs to the speed the ramp
        has reached: reset at a ramp's start instead, subject 07's 1.8 -> 1.0 m/s ramp missed its
        aim (RMS 0.110 m/s against 0.077-0.086; bench_speed.py)."""
        if not fresh and math.isfinite(reached):
            self.started_at[b] = reached
        ref, rb = float(self.started_at[b]), self.cfg.reset_beyond
        known = math.isfinite(ref)
        jump = rb > 0 and (not known or max(ref, start) > (1.0 + rb) * min(ref, start))
        gaps = rb > 0 and self.cfg.gap and self.cfg.warp > 0
        gait = gaps and known and self.speeds.gait(ref, self.cfg.warp) != self.speeds.gait(end, self.cfg.warp)
        if fresh or jump or gait:
            self.offset[b] = 0.0
        if fresh or jump or gait or start != end:
            self.started_at[b] = end
        return fresh or jump or gait

    def blend_speed(
        self,
        chars: NDArray[np.int64],
        command: Array,
        walked: Array,
        warping: NDArray[np.bool_] | None = None,
    ) -> Array:
        """The speed (len(chars),) at which to blend the tracks for these characters this frame,
        after moving each one's integral by the error between its command and walked speed
        (both (len(chars),)). ``warping``: which of them the warp plays (None: all, if on)."""
        if self.cfg.feedback and self.cfg.gain > 0:
            error = np.where(np.isfinite(walked), command - walked, 0.0)
            # what the warp takes up (its rate within half its reach) is left to it
            band = 0.5 * self.cfg.warp * command
            if warping is not None:
                band = np.where(warping, band, 0.0)
            error = np.sign(error) * np.maximum(np.abs(error) - band, 0.0)
            self.offset[chars] += self.cfg.gain * error / self.fps
        lo, hi = self.bounds
        blend = np.clip(command + self.offset[chars], lo, hi)
        self.offset[chars] = blend - command  # anti-windup: the integral stops at the bounds
        return np.asarray(blend, dtype=np.float64)

    def rate(self, command: Array, walked: Array) -> Array:
        """SpeedConfig.warp's rate for characters commanded ``command`` and walking ``walked`` in
        the network's own time (both (len(chars),)): command / walked within 1 +- warp; 1 where
        the walked speed is not known yet or warp is off."""
        return warp_rate(command, walked, self.cfg.warp)

    def top_stride(self, chars: NDArray[np.int64], blend: Array, command: Array, walked: Array) -> Array:
        """SpeedConfig.top_stride's factor on these characters' root steps (len(chars),): 1 + the
        integral of the relative shortfall of ``walked`` (the speed shown over the governor's
        window) against ``command`` (gain SpeedConfig.gain per second, within 0..top_stride)
        where the blend speed ``blend`` is held at the top bound; 1 (and the integral 0) below."""
        reach = self.cfg.top_stride
        if reach == 0:
            return np.ones(len(chars))
        top = self.at_top(blend)
        with np.errstate(invalid="ignore", divide="ignore"):
            short = np.where(np.isfinite(walked) & (command > 0), (command - walked) / command, 0.0)
        boost = np.clip(self.boost[chars] + self.cfg.gain * short / self.fps, 0.0, reach)
        self.boost[chars] = boost = np.where(top, boost, 0.0)
        return np.asarray(1.0 + boost, dtype=np.float64)

    def at_top(self, blend: Array) -> NDArray[np.bool_]:
        """Which blend speeds (from blend_speed) are held at the top bound: the fastest trial
        alone, all the blend can give."""
        return np.asarray(np.asarray(blend) >= self.bounds[1] - 1e-9, dtype=np.bool_)

    def top_pull(self, blend: Array, command: Array, walked: Array) -> Array:
        """SpeedConfig.top_pull's gain for characters blended at ``blend`` (from blend_speed),
        commanded ``command`` and walking ``walked`` (all (len(chars),)): 0 below the top bound."""
        shortfall = np.where(np.isfinite(walked), (command - walked) / (0.1 * command), 0.0)
        return np.where(self.at_top(blend), self.cfg.top_pull * np.clip(shortfall, 0.0, 1.0), 0.0)
