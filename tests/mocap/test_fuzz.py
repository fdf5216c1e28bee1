"""Property tests: randomly mutated real mocap texts either parse into a sane result or raise a
MotionManifoldError (a MocapFormatError names the file and a line within the text, or no line).
Any other exception fails.

The seeds are the real CMU subject-07 texts (07.asf, 07_01.amc cut to its first 40 frames, and a
20-frame BVH written by write_bvh), read from ``data_dir``. Runs are derandomized, so deterministic.

The generators include the inputs behind bugs this suite found and the library fixed: characters
that ``str.isdigit()`` accepts but ``int()`` rejects (superscripts), subnormal frame times, raw
non-UTF-8 bytes.
"""

from __future__ import annotations

import math
import random
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context

from motionmanifold.errors import MocapFormatError, MotionManifoldError
from motionmanifold.mocap.amc import parse_amc
from motionmanifold.mocap.asf import AsfSkeleton, parse_asf
from motionmanifold.mocap.bvh import read_bvh, validate_bvh_text, write_bvh
from motionmanifold.mocap.motion import Motion

pytestmark = pytest.mark.realdata

AMC_FRAMES = 40
BVH_FRAMES = 20
ASF_PATH = "fuzz/07.asf"
AMC_PATH = "fuzz/07_01.amc"

FUZZ = settings(
    max_examples=600,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
    ],
)

NASTY = [
    "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e999", "-1e999", "1e308", "-1e308", "1e-300",
    "0", "-0", "1", "-1", "2", "41", "99999", "0.0", "1.5", "1_0", "0x10", "1e", ".", "-", "+", "",
    "((", "))", "(", ")", "(1", "2)", "#", "##", ":", "root", "begin", "end", "name", "dof", "limits",
    "axis", "direction", "length", "order", "id", ":hierarchy", ":bonedata", ":root", ":units", ":name",
    ":documentation", ":FULLY-SPECIFIED", ":DEGREES", ":RADIANS", ":SKIN", "XYZ", "XXZ", "xyz", "ZYX",
    "rx", "rw", "tx", "l", "lfemur", "lhipjoint", "rtoes", "thorax", "head", "{", "}", "HIERARCHY",
    "ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "Frames:", "Frame", "Time:",
    "Xrotation", "Yrotation", "Wrotation", "Xposition", "6", "3", "\t", "\u00e9", "\u0661", "\ufeff",
    "\x00", "\r", "\x0c", "\x85", "\u2028",
]  # fmt: skip


_CHARS = st.characters(exclude_categories=["Cs"])
# numbers as a file could hold them; hypothesis favours boundary floats, subnormals included
_FLOAT = st.floats()
EDGE_NUMBERS = [
    "0", "-0.0", "+0", "1e-300", "1e-308", "2.2250738585072014e-308", "1e308", "1.7976931348623157e308",
    "1e309", "-1e309", "4294967296", "18446744073709551616", "0.008333", "1e-6", "00", "007", "+5",
]  # fmt: skip
_POSITIVE = st.floats(min_value=2.2250738585072014e-308, allow_infinity=True)
_NUMBER = st.one_of(
    st.sampled_from(EDGE_NUMBERS),
    _FLOAT.map(repr),
    _FLOAT.map(lambda x: f"{x:.6g}"),
    st.integers(-5, 200).map(str),
)
_TOKEN = st.one_of(st.sampled_from(NASTY), _NUMBER, st.text(_CHARS, max_size=8))
_LINE = st.one_of(
    st.sampled_from(NASTY),
    st.text(_CHARS, max_size=40),
    st.lists(_TOKEN, min_size=1, max_size=6).map(" ".join),
)
_KINDS = ("delete", "duplicate", "truncate", "replace_token", "swap", "insert", "replace_line")


def _amc_hot(raw: str) -> bool:
    """Header and frame-number lines: few among the bone lines, so drawn from on purpose."""
    tokens = raw.split()
    return not tokens or tokens[0][:1] in ":#" or (len(tokens) == 1 and tokens[0].isdigit())


def _bvh_hot(raw: str) -> bool:
    """The BVH lines that start at column 0 but are no frame lines: HIERARCHY, ROOT, the root's
    braces and the MOTION header."""
    tokens = raw.split()
    return not tokens or (raw[:1].strip() != "" and not tokens[0].lstrip("-")[:1].isdigit())


@st.composite
def mutated(
    draw: st.DrawFn, text: str, max_mutations: int = 3, hot: Callable[[str], bool] | None = None
) -> str:
    """``text`` after 1..max_mutations random edits (never the empty text, see the module doc).

    Edited lines are drawn uniformly, or (when ``hot`` is given) half the time among the lines it
    selects, so that rare structural lines are hit as often as the bulk of numeric lines.
    """

    def index(lines: list[str], label: str, among: list[int] | None = None) -> int:
        pool = among if among is not None else list(range(len(lines)))
        hot_pool = [k for k in pool if hot(lines[k])] if hot is not None else []
        use_hot: bool = draw(st.booleans(), label=f"{label}_hot") if hot_pool else False
        chosen: int = draw(st.sampled_from(hot_pool if use_hot else pool), label=label)
        return chosen

    s = text
    for _ in range(draw(st.integers(1, max_mutations), label="n_mutations")):
        lines = s.split("\n")
        n = len(lines)
        kind = draw(st.sampled_from(_KINDS), label="kind")
        if kind == "delete":
            i = index(lines, "start")
            del lines[i : draw(st.integers(i + 1, min(n, i + 60)), label="stop")]
        elif kind == "duplicate":
            i = index(lines, "source")
            lines.insert(index(lines, "target"), lines[i])
        elif kind == "truncate":
            s = s[: draw(st.integers(1, max(1, len(s) - 1)), label="cut")]
            continue
        elif kind == "replace_token":
            with_tokens = [k for k, raw in enumerate(lines) if raw.split()]
            if not with_tokens:
                continue
            i = index(lines, "line", with_tokens)
            tokens = lines[i].split()
            tokens[draw(st.integers(0, len(tokens) - 1), label="which")] = draw(_TOKEN, label="token")
            lines[i] = lines[i][: len(lines[i]) - len(lines[i].lstrip())] + " ".join(tokens)
        elif kind == "swap":
            i, j = index(lines, "first"), index(lines, "second")
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "insert":
            lines.insert(index(lines, "at"), draw(_LINE, label="new"))
        else:
            lines[index(lines, "at")] = draw(_LINE, label="new")
        s = "\n".join(lines)
    return s if s else "\n"


def _event(label: str) -> None:
    if currently_in_test_context():
        event(label)


def _check_error(e: MotionManifoldError, text: str, path: str) -> None:
    """A MocapFormatError names ``path`` and a line within ``text`` (1..lines+1) or no line."""
    _event(f"{type(e).__name__}{'' if getattr(e, 'line', 0) is not None else ' (no line)'}")
    if not isinstance(e, MocapFormatError):
        return  # SkeletonMismatchError & co: typed, which is all that is asked of them here
    assert e.path == path, str(e)
    n = len(text.splitlines())
    assert e.line is None or (type(e.line) is int and 1 <= e.line <= n + 1), f"line {e.line} of {n}: {e}"
    where = path if e.line is None else f"{path}:{e.line}"
    assert str(e) == f"{where}: {e.reason}"
    assert e.reason and len(str(e).splitlines()) == 1  # the CLI prints it as one line


def _amc_property(text: str, seeds: Seeds) -> None:
    """Parse AMC text against the real skeleton: a sane motion, or an error naming a real line."""
    try:
        m = parse_amc(text, seeds.asf, path=AMC_PATH)
    except MotionManifoldError as e:
        _check_error(e, text, AMC_PATH)
        return
    _check_motion(m, seeds.n_joints)


def _check_motion(m: Motion, n_joints: int | None = None) -> None:
    _event("parsed")
    n = m.n_frames
    j = m.skeleton.n_joints
    assert n >= 1 and (n_joints is None or j == n_joints)
    assert m.rotations.shape == (n, j, 3, 3) and m.root_positions.shape == (n, 3)
    assert np.all(np.isfinite(m.rotations)) and np.all(np.isfinite(m.root_positions))
    assert np.allclose(m.rotations @ np.swapaxes(m.rotations, -1, -2), np.eye(3), atol=1e-6)
    assert math.isfinite(m.fps) and m.fps > 0
    assert m.skeleton.offsets.shape == (j, 3) and np.all(np.isfinite(m.skeleton.offsets))


def _check_asf(a: AsfSkeleton) -> None:
    assert a.joint_order[0] == "root"
    assert sorted(a.joint_order[1:]) == sorted(a.bones)
    for b in a.bones.values():
        assert b.direction.shape == (3,) and np.all(np.isfinite(b.direction))
        assert abs(float(np.linalg.norm(b.direction)) - 1.0) < 1e-9
        assert math.isfinite(b.length) and b.length >= 0
        assert set(b.dofs) <= {"rx", "ry", "rz"} and len(b.limits) in (0, len(b.dofs))
        assert sorted(b.axis_order) == ["X", "Y", "Z"] and np.all(np.isfinite(b.axis_angles))
    assert sorted(a.root_axis) == ["X", "Y", "Z"]
    assert np.all(np.isfinite(a.root_position)) and np.all(np.isfinite(a.root_orientation))
    assert a.length_scale > 0 and a.angle_unit in ("deg", "rad")


# ---------------------------------------------------------------------------------------------------
# seeds


class Seeds:
    """The unmutated texts, the real skeleton and a scratch folder; a short repr, so that a failing
    example does not print whole files."""

    def __init__(self, data_dir: Path, scratch: Path) -> None:
        self.asf_text = (data_dir / "07.asf").read_text(encoding="latin-1")
        self.asf = parse_asf(self.asf_text, ASF_PATH)
        self.n_joints = self.asf.to_skeleton().n_joints
        lines = (data_dir / "07_01.amc").read_text(encoding="latin-1").splitlines()
        starts = [i for i, raw in enumerate(lines) if re.fullmatch(r"\s*\d+\s*", raw)]
        self.amc_text = "\n".join(lines[: starts[AMC_FRAMES]]) + "\n"
        self.amc = parse_amc(self.amc_text, self.asf, path=AMC_PATH, name="07_01")
        self.dir = scratch
        self.bvh_path = scratch / "seed.bvh"
        write_bvh(self.amc.slice(0, BVH_FRAMES), self.bvh_path)
        self.bvh_text = self.bvh_path.read_text(encoding="latin-1")
        self.bvh = read_bvh(self.bvh_path)

    def __repr__(self) -> str:
        return f"<seeds: 07.asf, 07_01.amc[:{AMC_FRAMES} frames], BVH of {BVH_FRAMES} frames>"


@pytest.fixture(scope="module")
def seeds(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Seeds:
    return Seeds(data_dir, tmp_path_factory.mktemp("fuzz"))


def test_seeds_parse(seeds: Seeds) -> None:
    _check_asf(seeds.asf)
    assert seeds.amc.n_frames == AMC_FRAMES and seeds.bvh.n_frames == BVH_FRAMES
    _check_motion(seeds.amc, seeds.n_joints)
    _check_motion(seeds.bvh, seeds.n_joints)


# ---------------------------------------------------------------------------------------------------
# properties


@FUZZ
@given(data=st.data())
def test_fuzz_asf(data: st.DataObject, seeds: Seeds) -> None:
    """A mutated 07.asf parses into a consistent skeleton, or fails with a located error; a
    skeleton that parses then reads the real motion, or the motion fails with a located error."""
    text = data.draw(mutated(seeds.asf_text), label="asf")
    try:
        skel = parse_asf(text, ASF_PATH)
    except MotionManifoldError as e:
        _check_error(e, text, ASF_PATH)
        return
    _check_asf(skel)
    try:
        sk = skel.to_skeleton()
    except MotionManifoldError:
        return
    assert sk.n_joints == len(skel.bones) + 1 and sk.names[0] == "root"
    try:
        m = parse_amc(seeds.amc_text, skel, path=AMC_PATH)
    except MotionManifoldError as e:
        _check_error(e, seeds.amc_text, AMC_PATH)
        return
    _check_motion(m, sk.n_joints)
    assert m.n_frames == AMC_FRAMES


@FUZZ
@given(data=st.data())
def test_fuzz_amc(data: st.DataObject, seeds: Seeds) -> None:
    text = data.draw(mutated(seeds.amc_text, hot=_amc_hot), label="amc")
    try:
        m = parse_amc(text, seeds.asf, path=AMC_PATH, name="fuzz")
    except MotionManifoldError as e:
        _check_error(e, text, AMC_PATH)
        return
    _check_motion(m, seeds.n_joints)
    frame_numbers = [raw for raw in text.splitlines() if re.fullmatch(r"\s*\d+\s*", raw)]
    assert m.n_frames == len(frame_numbers)


@FUZZ
@given(data=st.data())
def test_fuzz_amc_header(data: st.DataObject, seeds: Seeds) -> None:
    """Header edits (keywords dropped, repeated, moved or replaced) with fewer body edits."""
    lines = seeds.amc_text.split("\n")
    head = data.draw(
        st.lists(st.sampled_from([":FULLY-SPECIFIED", ":DEGREES", ":RADIANS", "# c", ""]), max_size=4)
    )
    text = data.draw(mutated("\n".join([*head, *lines[3:]]), max_mutations=1, hot=_amc_hot), label="amc")
    _amc_property(text, seeds)


@FUZZ
@given(data=st.data())
def test_fuzz_bvh_validate(data: st.DataObject, seeds: Seeds) -> None:
    text = data.draw(mutated(seeds.bvh_text, hot=_bvh_hot), label="bvh")
    try:
        n = validate_bvh_text(text, "fuzz.bvh")
    except MotionManifoldError as e:
        _check_error(e, text, "fuzz.bvh")
        return
    _event("parsed")
    lines = text.splitlines()
    joints = sum(1 for raw in lines if raw.split()[:1] == ["JOINT"])
    assert n == 6 + 3 * joints
    t = next(i for i, raw in enumerate(lines) if raw.split()[:2] == ["Frame", "Time:"])
    assert all(len(raw.split()) == n for raw in lines[t + 1 :] if raw.split())


@settings(FUZZ, max_examples=400)
@given(data=st.data())
def test_fuzz_bvh_read(data: st.DataObject, seeds: Seeds) -> None:
    """read_bvh on a mutated file: a sane motion, or the very error validate_bvh_text reports, or
    (when only pybvh objects) a MocapFormatError for the file."""
    text = data.draw(mutated(seeds.bvh_text, hot=_bvh_hot), label="bvh")
    p = seeds.dir / "fuzz.bvh"
    p.write_bytes(text.encode("utf-8"))
    _read_bvh_property(p)


_BYTES = st.binary(min_size=1, max_size=6)


@settings(FUZZ, max_examples=300)
@given(data=st.data())
def test_fuzz_bvh_bytes(data: st.DataObject, seeds: Seeds) -> None:
    """Raw bytes (not necessarily UTF-8) spliced into the file: we read latin-1, pybvh its own way."""
    raw = seeds.bvh_text.encode("latin-1")
    at = data.draw(st.integers(0, len(raw)), label="offset")
    cut = data.draw(st.integers(0, 8), label="removed")
    blob = raw[:at] + data.draw(_BYTES, label="bytes") + raw[at + cut :]
    p = seeds.dir / "fuzz_bytes.bvh"
    p.write_bytes(blob)
    _read_bvh_property(p)


def _read_bvh_property(p: Path) -> None:
    text = p.read_bytes().decode("latin-1")  # what the library reads
    try:
        expected: MotionManifoldError | None = None
        n = validate_bvh_text(text, str(p))
    except MotionManifoldError as e:
        expected = e
    try:
        m = read_bvh(p)
    except MotionManifoldError as e:
        _check_error(e, text, str(p))
        if expected is not None:
            assert str(e) == str(expected)
        return
    assert expected is None, f"validate_bvh_text failed ({expected}) but read_bvh succeeded"
    _check_motion(m)
    assert 6 + 3 * (m.skeleton.n_joints - 1) == n
    frames = next(raw.split() for raw in text.splitlines() if raw.split()[:1] == ["Frames:"])
    assert m.n_frames == int(frames[1])


@settings(FUZZ, max_examples=400)
@given(data=st.data())
def test_fuzz_bvh_motion_header(data: st.DataObject, seeds: Seeds) -> None:
    """Random values on the ``Frames:`` and ``Frame Time:`` lines, where few edits land otherwise."""
    lines = seeds.bvh_text.split("\n")
    f = next(i for i, raw in enumerate(lines) if raw.startswith("Frames:"))
    frames = data.draw(st.one_of(st.just(str(BVH_FRAMES)), _NUMBER, _TOKEN), label="frames")
    time = data.draw(st.one_of(_NUMBER, _POSITIVE.map(repr), _TOKEN), label="frame_time")
    lines[f] = f"Frames: {frames}"
    lines[f + 1] = f"Frame Time: {time}"
    p = seeds.dir / "fuzz_header.bvh"
    p.write_bytes("\n".join(lines).encode("utf-8"))
    _read_bvh_property(p)


@settings(FUZZ, max_examples=300)
@given(data=st.data())
def test_fuzz_amc_frame_number(data: st.DataObject, seeds: Seeds) -> None:
    """A random token (or two) where a frame number stands."""
    lines = seeds.amc_text.split("\n")
    starts = [i for i, raw in enumerate(lines) if re.fullmatch(r"\s*\d+\s*", raw)]
    i = data.draw(st.sampled_from(starts), label="frame")
    lines[i] = " ".join(data.draw(st.lists(_TOKEN, min_size=1, max_size=2), label="tokens"))
    text = "\n".join(lines)
    _amc_property(text, seeds)


# ---------------------------------------------------------------------------------------------------
# edits that must not change what is read

# comment text: no line-break characters (str.splitlines() also breaks at \x0b \x0c \x1c-\x1e \x85
# \u2028 \u2029, a known bug, see test_amc_comment_with_odd_control_char)
_COMMENT_CHARS = "abc XYZ 0123456789 #:{}()-+.,;\t\u00e9\u00fc\u00b0\u4e2d\u0416\u20ac"


def _reformat(token: str, style: int) -> str:
    """The same float written another way (parsing to exactly the same value); other tokens as is."""
    if "." not in token:
        return token  # integers (counts, frame numbers, ids) and words stay
    try:
        v = float(token)
    except ValueError:
        return token
    forms = [repr(v), f"{v:.17g}", f"{v:.17e}", token if token.startswith(("-", "+")) else "+" + token]
    return forms[style % len(forms)]


@st.composite
def benign(draw: st.DrawFn, text: str, comments: bool) -> str:
    """Re-indent, pad, add blank (and, where the format has them, comment) lines, rewrite numbers
    and switch to CRLF line ends; none of which may change the parsed result. Per-line choices come
    from one seeded ``random.Random``, so the drawn data stays small."""
    rng = random.Random(draw(st.integers(0, 2**32 - 1), label="seed"))
    p_edit = draw(st.sampled_from([0.02, 0.3, 1.0]), label="edit_rate")
    style = draw(st.integers(0, 3), label="style")
    eol = draw(st.sampled_from(["\n", "\r\n"]), label="eol")

    def pad() -> str:
        return "".join(rng.choice(" \t") for _ in range(rng.randrange(4)))

    out: list[str] = []
    for raw in text.split("\n"):
        if rng.random() < p_edit / 4:
            out.append(pad())
        if comments and rng.random() < p_edit / 4:
            out.append(pad() + "#" + "".join(rng.choice(_COMMENT_CHARS) for _ in range(rng.randrange(30))))
        tokens = raw.split()
        if tokens and rng.random() < p_edit:
            sep = rng.choice([" ", "\t", "  ", " \t "])
            raw = pad() + sep.join([tokens[0], *(_reformat(t, style) for t in tokens[1:])]) + pad()
        out.append(raw)
    return eol.join(out)


@settings(FUZZ, max_examples=150)
@given(data=st.data())
def test_fuzz_amc_benign(data: st.DataObject, seeds: Seeds) -> None:
    ref = seeds.amc
    text = data.draw(benign(seeds.amc_text, comments=True), label="amc")
    m = parse_amc(text, seeds.asf, path=AMC_PATH)
    assert m.n_frames == ref.n_frames
    assert np.array_equal(m.rotations, ref.rotations) and np.array_equal(m.root_positions, ref.root_positions)


@settings(FUZZ, max_examples=150)
@given(data=st.data())
def test_fuzz_asf_benign(data: st.DataObject, seeds: Seeds) -> None:
    text = data.draw(benign(seeds.asf_text, comments=True), label="asf")
    skel = parse_asf(text, ASF_PATH)
    assert skel.joint_order == seeds.asf.joint_order and skel.hierarchy == seeds.asf.hierarchy
    for name, b in seeds.asf.bones.items():
        c = skel.bones[name]
        assert (c.dofs, c.limits, c.axis_order, c.length) == (b.dofs, b.limits, b.axis_order, b.length)
        assert np.array_equal(c.direction, b.direction) and np.array_equal(c.axis_angles, b.axis_angles)
    ref = seeds.amc
    m = parse_amc(seeds.amc_text, skel)
    assert np.array_equal(m.rotations, ref.rotations) and np.array_equal(m.root_positions, ref.root_positions)


@settings(FUZZ, max_examples=150)
@given(data=st.data())
def test_fuzz_bvh_benign(data: st.DataObject, seeds: Seeds) -> None:
    ref = seeds.bvh
    text = data.draw(benign(seeds.bvh_text, comments=False), label="bvh")
    p = seeds.dir / "fuzz_benign.bvh"
    p.write_bytes(text.encode("latin-1"))
    m = read_bvh(p)
    assert m.skeleton.names == ref.skeleton.names and m.skeleton.parents == ref.skeleton.parents
    assert np.array_equal(m.skeleton.offsets, ref.skeleton.offsets)
    assert m.fps == ref.fps and m.n_frames == ref.n_frames
    assert np.array_equal(m.rotations, ref.rotations) and np.array_equal(m.root_positions, ref.root_positions)
