"""Bad input: every defect in a mocap file must raise a MotionManifoldError (mostly MocapFormatError)
that names the file and the right line; the CLI must turn it into one stderr line and exit code 2.

Each case mutates the real CMU subject-07 texts (read from ``data_dir``, never copied into the repo)
and writes the mutated copy into ``tmp_path``. Expected line numbers are computed from the mutation.
Tests named after a bug (empty files, odd digits, subnormal frame times, duplicate or non-ASCII
joint names, stray line separators, an output path that is a folder) pin bugs found and fixed.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from motionmanifold.errors import DatasetError, MocapFormatError, MotionManifoldError
from motionmanifold.mocap.amc import parse_amc, read_amc
from motionmanifold.mocap.asf import AsfSkeleton, parse_asf, read_asf
from motionmanifold.mocap.bvh import read_bvh, validate_bvh_text, write_bvh
from motionmanifold.mocap.dataset import load_dataset

pytestmark = pytest.mark.realdata

BVH_FRAMES = 20

# ---------------------------------------------------------------------------------------------------
# helpers


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="latin-1").splitlines()


def _write(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="latin-1")
    return path


def _check(exc: BaseException, path: Path | str, line: int | None) -> MocapFormatError:
    """``exc`` is a MocapFormatError naming ``path`` and ``line`` (1-based), in attributes and text."""
    assert isinstance(exc, MocapFormatError) and type(exc) is MocapFormatError, f"{type(exc).__name__}: {exc}"
    assert exc.path == str(path)
    assert exc.line == line, f"reported line {exc.line}, expected {line}: {exc}"
    where = f"{path}:{line}: " if line is not None else f"{path}: "
    assert str(exc).startswith(where), str(exc)
    assert exc.reason and str(exc) == where + exc.reason
    return exc


def _frame_starts(lines: list[str]) -> list[int]:
    """0-based indices of the frame-number lines of an AMC text."""
    return [i for i, raw in enumerate(lines) if re.fullmatch(r"\s*\d+\s*", raw)]


def _bone_block(lines: list[str], name: str) -> tuple[int, int]:
    """0-based (begin, end) line indices of an ASF bone block."""
    at = next(i for i, raw in enumerate(lines) if raw.split() == ["name", name])
    begin = max(i for i in range(at) if lines[i].split() == ["begin"])
    end = min(i for i in range(at, len(lines)) if lines[i].split() == ["end"])
    return begin, end


def _field(lines: list[str], bone: str, key: str) -> int:
    """0-based index of a field's line (``direction``, ``dof``, ...) inside a bone block."""
    begin, end = _bone_block(lines, bone)
    return next(i for i in range(begin, end) if lines[i].split()[:1] == [key])


def _hier_line(lines: list[str], parent: str) -> int:
    h = next(i for i, raw in enumerate(lines) if raw.strip() == ":hierarchy")
    return next(i for i in range(h, len(lines)) if lines[i].split()[:1] == [parent])


def _replace_token(raw: str, index: int, new: str) -> str:
    tokens = raw.split()
    tokens[index] = new
    return raw[: len(raw) - len(raw.lstrip())] + " ".join(tokens)


def _raises(fn: Callable[..., object], *args: object, **kwargs: object) -> MotionManifoldError:
    """The MotionManifoldError ``fn`` raises; any other exception (or none) fails the test."""
    with pytest.raises(MotionManifoldError) as info:
        fn(*args, **kwargs)
    return info.value


# ---------------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def amc_lines(data_dir: Path) -> list[str]:
    return _lines(data_dir / "07_01.amc")


@pytest.fixture(scope="module")
def asf_lines(data_dir: Path) -> list[str]:
    return _lines(data_dir / "07.asf")


@pytest.fixture(scope="module")
def short_amc(amc_lines: list[str]) -> list[str]:
    """07_01.amc cut after its 60th frame (the real header and frames, for speed)."""
    return amc_lines[: _frame_starts(amc_lines)[60]]


@pytest.fixture(scope="module")
def bvh_lines(tmp_path_factory: pytest.TempPathFactory, short_amc: list[str], asf: AsfSkeleton) -> list[str]:
    """A real motion's first frames written by write_bvh, as lines."""
    motion = parse_amc("\n".join(short_amc), asf, name="07_01")
    path = tmp_path_factory.mktemp("bvh") / "07_01.bvh"
    write_bvh(motion.slice(0, BVH_FRAMES), path)
    return _lines(path)


def _bvh_index(lines: list[str], head: str) -> int:
    return next(i for i, raw in enumerate(lines) if raw.strip().startswith(head))


def test_fixtures_are_sound(
    data_dir: Path, asf: AsfSkeleton, short_amc: list[str], bvh_lines: list[str]
) -> None:
    """The unmutated texts parse, so every failure below is due to its mutation."""
    m = read_amc(data_dir / "07_01.amc", asf)
    assert m.n_frames == len(_frame_starts(_lines(data_dir / "07_01.amc")))
    assert parse_amc("\n".join(short_amc), asf).n_frames == 60
    n_joints = sum(1 for raw in bvh_lines if raw.split()[:1] in (["ROOT"], ["JOINT"]))
    assert validate_bvh_text("\n".join(bvh_lines)) == 6 + 3 * (n_joints - 1)


# ---------------------------------------------------------------------------------------------------
# AMC


def test_amc_truncated_mid_frame(tmp_path: Path, amc_lines: list[str], asf: AsfSkeleton) -> None:
    starts = _frame_starts(amc_lines)
    k = len(starts) // 2  # a frame in the middle of the real file
    kept = 10  # bone lines of frame k that survive the cut
    cut = amc_lines[: starts[k] + 1 + kept]
    lost = [raw.split()[0] for raw in amc_lines[starts[k] + 1 + kept : starts[k + 1]]]
    p = _write(tmp_path / "07_01.amc", cut)
    e = _check(_raises(read_amc, p, asf), p, starts[k] + 1)  # the incomplete frame's number line
    assert "lacks" in e.reason
    assert all(b in e.reason for b in lost)


def test_amc_truncated_mid_line(tmp_path: Path, amc_lines: list[str], asf: AsfSkeleton) -> None:
    starts = _frame_starts(amc_lines)
    k = len(starts) // 3
    i = next(j for j in range(starts[k] + 1, starts[k + 1]) if amc_lines[j].split()[0] == "lfemur")
    first = amc_lines[i].split()[1]
    raw = amc_lines[i]
    text = "\n".join(amc_lines[:i]) + "\n" + raw[: raw.index(first) + len(first)]  # bone line lacks values
    p = tmp_path / "07_01.amc"
    p.write_text(text, encoding="latin-1")
    e = _check(_raises(read_amc, p, asf), p, i + 1)
    assert "lfemur" in e.reason and "needs 3 values, found 1" in e.reason


def test_amc_unknown_bone(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    lines = list(short_amc)
    i = _frame_starts(lines)[7] + 5
    lines[i] = _replace_token(lines[i], 0, "lfemurx")
    p = _write(tmp_path / "07_01.amc", lines)
    e = _check(_raises(read_amc, p, asf), p, i + 1)
    assert "lfemurx" in e.reason and "not a bone" in e.reason


def test_amc_bone_without_dof(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    assert asf.bones["lhipjoint"].dofs == ()
    lines = list(short_amc)
    i = _frame_starts(lines)[3] + 2
    lines.insert(i, "lhipjoint 0 0 0")
    p = _write(tmp_path / "07_01.amc", lines)
    e = _check(_raises(read_amc, p, asf), p, i + 1)
    assert "lhipjoint" in e.reason and "no dof" in e.reason


@pytest.mark.parametrize("token", ["abc", "1.2.3", "--5", "0x10", "1,5"])
def test_amc_non_numeric_value(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton, token: str) -> None:
    lines = list(short_amc)
    i = _frame_starts(lines)[40] + 1  # the root line of frame 41
    lines[i] = _replace_token(lines[i], 4, token)
    p = _write(tmp_path / "07_01.amc", lines)
    e = _check(_raises(read_amc, p, asf), p, i + 1)
    assert "not a number" in e.reason and repr(token) in e.reason


@pytest.mark.parametrize("token", ["nan", "NaN", "inf", "-inf", "1e999", "-1e400"])
def test_amc_non_finite_value(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton, token: str) -> None:
    lines = list(short_amc)
    starts = _frame_starts(lines)
    i = next(j for j in range(starts[12], starts[13]) if lines[j].split()[0] == "rhumerus")
    lines[i] = _replace_token(lines[i], 2, token)
    p = _write(tmp_path / "07_01.amc", lines)
    e = _check(_raises(read_amc, p, asf), p, i + 1)
    assert "not finite" in e.reason


def test_amc_frame_number_gap(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    starts = _frame_starts(short_amc)
    lines = short_amc[: starts[9]] + short_amc[starts[10] :]  # frame 10 deleted
    p = _write(tmp_path / "07_01.amc", lines)
    e = _check(_raises(read_amc, p, asf), p, starts[9] + 1)  # where frame 11 now starts
    assert "frame number 11 where 10 was expected" in e.reason


def test_amc_frame_number_out_of_order(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    lines = list(short_amc)
    i = _frame_starts(lines)[0]
    lines[i] = "0"
    p = _write(tmp_path / "07_01.amc", lines)
    _check(_raises(read_amc, p, asf), p, i + 1)


def test_amc_bone_twice_in_frame(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    lines = list(short_amc)
    i = _frame_starts(lines)[20] + 4
    bone = lines[i].split()[0]
    lines.insert(i + 1, lines[i])
    p = _write(tmp_path / "07_01.amc", lines)
    e = _check(_raises(read_amc, p, asf), p, i + 2)  # the second copy
    assert bone in e.reason and "twice" in e.reason


def test_amc_missing_fully_specified(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    lines = [raw for raw in short_amc if raw.strip() != ":FULLY-SPECIFIED"]
    assert len(lines) == len(short_amc) - 1
    p = _write(tmp_path / "07_01.amc", lines)
    e = _raises(read_amc, p, asf)
    # the header is where the keyword belongs: line 1, or the first frame line that ends the header
    assert isinstance(e, MocapFormatError)
    _check(e, p, e.line)
    assert e.line in (1, _frame_starts(lines)[0] + 1)
    assert "FULLY-SPECIFIED" in e.reason


def test_amc_header_keyword_after_first_frame(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    lines = list(short_amc)
    i = _frame_starts(lines)[2]
    lines.insert(i, ":DEGREES")
    p = _write(tmp_path / "07_01.amc", lines)
    _check(_raises(read_amc, p, asf), p, i + 1)


def test_amc_bone_before_first_frame(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    lines = list(short_amc)
    i = _frame_starts(lines)[0]
    lines.insert(i, lines[i + 1])
    p = _write(tmp_path / "07_01.amc", lines)
    e = _check(_raises(read_amc, p, asf), p, i + 1)
    assert "before the first frame" in e.reason


@pytest.mark.parametrize("text", ["", "\n\n", "# just a comment\n", ":FULLY-SPECIFIED\n:DEGREES\n"])
def test_amc_empty_file(tmp_path: Path, asf: AsfSkeleton, text: str) -> None:
    p = tmp_path / "07_01.amc"
    p.write_text(text, encoding="latin-1")
    e = _raises(read_amc, p, asf)
    assert type(e) is MocapFormatError and e.path == str(p) and str(e).startswith(f"{p}:")
    assert "no frames" in e.reason


@pytest.mark.parametrize("kind", ["amc", "asf", "bvh"])
def test_empty_file_line_is_not_zero(tmp_path: Path, asf: AsfSkeleton, kind: str) -> None:
    p = tmp_path / f"empty.{kind}"
    p.write_text("", encoding="latin-1")
    reader = {"amc": lambda: read_amc(p, asf), "asf": lambda: read_asf(p), "bvh": lambda: read_bvh(p)}[kind]
    e = _raises(reader)
    assert type(e) is MocapFormatError
    assert e.line is None or e.line == 1, str(e)


def test_amc_missing_file(tmp_path: Path, asf: AsfSkeleton) -> None:
    p = tmp_path / "nope.amc"
    e = _check(_raises(read_amc, p, asf), p, None)
    assert "cannot read" in e.reason


def test_amc_against_asf_without_a_bone(
    tmp_path: Path, data_dir: Path, asf_lines: list[str], amc_lines: list[str]
) -> None:
    """07_01.amc read against 07.asf with ``ltoes`` removed (bone block and hierarchy entry)."""
    lines = list(asf_lines)
    begin, end = _bone_block(lines, "ltoes")
    del lines[begin : end + 1]
    h = _hier_line(lines, "lfoot")
    assert lines[h].split() == ["lfoot", "ltoes"]
    lines[h] = "    lfoot"
    skel = read_asf(_write(tmp_path / "07.asf", lines))
    assert "ltoes" not in skel.bones
    amc = data_dir / "07_01.amc"
    i = next(j for j, raw in enumerate(amc_lines) if raw.split()[:1] == ["ltoes"])
    e = _check(_raises(read_amc, amc, skel), amc, i + 1)
    assert "ltoes" in e.reason and "not a bone" in e.reason


def test_amc_against_asf_with_a_dof_removed(
    tmp_path: Path, data_dir: Path, asf_lines: list[str], amc_lines: list[str]
) -> None:
    """07.asf's ``lfemur`` loses its ``rz`` dof (and limit), so 07_01.amc's lfemur lines hold one too many."""
    lines = list(asf_lines)
    d = _field(lines, "lfemur", "dof")
    assert lines[d].split() == ["dof", "rx", "ry", "rz"]
    lines[d] = "    dof rx ry"
    lim = _field(lines, "lfemur", "limits")
    assert lines[lim + 2].strip().startswith("(")
    del lines[lim + 2]
    skel = read_asf(_write(tmp_path / "07.asf", lines))
    assert skel.bones["lfemur"].dofs == ("rx", "ry")
    amc = data_dir / "07_01.amc"
    i = next(j for j, raw in enumerate(amc_lines) if raw.split()[:1] == ["lfemur"])
    e = _check(_raises(read_amc, amc, skel), amc, i + 1)
    assert "lfemur" in e.reason and "needs 2 values, found 3" in e.reason


@pytest.mark.parametrize("token", ["\u00b2", "\u00b9", "\u2460"])
def test_amc_frame_number_non_decimal_digit(
    tmp_path: Path, short_amc: list[str], asf: AsfSkeleton, token: str
) -> None:
    lines = list(short_amc)
    i = _frame_starts(lines)[1]
    lines[i] = token
    p = tmp_path / "07_01.amc"
    e = _raises(parse_amc, "\n".join(lines) + "\n", asf, path=str(p))
    _check(e, p, i + 1)


@pytest.mark.parametrize("sep", ["\x85", "\x0c", "\x1c"])
def test_amc_comment_with_odd_control_char(
    tmp_path: Path, short_amc: list[str], asf: AsfSkeleton, sep: str
) -> None:
    lines = [*short_amc[:1], f"# edited{sep}by hand", *short_amc[1:]]
    p = _write(tmp_path / "07_01.amc", lines)
    assert read_amc(p, asf).n_frames == 60


def test_amc_line_number_after_form_feed(tmp_path: Path, short_amc: list[str], asf: AsfSkeleton) -> None:
    lines = list(short_amc)
    lines[0] = lines[0] + "\x0c"  # a form feed at the end of the first comment line
    i = _frame_starts(lines)[5] + 3
    lines[i] = _replace_token(lines[i], 1, "abc")
    p = _write(tmp_path / "07_01.amc", lines)
    _check(_raises(read_amc, p, asf), p, i + 1)


# ---------------------------------------------------------------------------------------------------
# ASF


def _asf_error(tmp_path: Path, lines: list[str], line: int | None) -> MocapFormatError:
    p = _write(tmp_path / "07.asf", lines)
    return _check(_raises(read_asf, p), p, line)


def test_asf_truncated_before_hierarchy(tmp_path: Path, asf_lines: list[str]) -> None:
    h = next(i for i, raw in enumerate(asf_lines) if raw.strip() == ":hierarchy")
    lines = asf_lines[:h]
    e = _asf_error(tmp_path, lines, len(lines))
    assert "hierarchy" in e.reason


def test_asf_truncated_inside_hierarchy(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = asf_lines[:-3]  # the hierarchy block never reaches its 'end'
    assert asf_lines[-1].strip() == "end"
    e = _asf_error(tmp_path, lines, len(lines))
    assert "hierarchy" in e.reason


def test_asf_truncated_inside_bone_block(tmp_path: Path, asf_lines: list[str]) -> None:
    begin, _ = _bone_block(asf_lines, "lfemur")
    lines = asf_lines[: _field(asf_lines, "lfemur", "length") + 1]
    e = _asf_error(tmp_path, lines, len(lines))
    assert f"line {begin + 1}" in e.reason


def test_asf_truncated_inside_bonedata_before_any_bone(tmp_path: Path, asf_lines: list[str]) -> None:
    b = next(i for i, raw in enumerate(asf_lines) if raw.strip() == ":bonedata")
    lines = asf_lines[: b + 1]
    e = _asf_error(tmp_path, lines, len(lines))
    assert "bone" in e.reason


def test_asf_bone_block_missing_end(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    begin, end = _bone_block(lines, "ltibia")
    del lines[end]  # the next 'begin' now opens inside ltibia's block
    e = _asf_error(tmp_path, lines, end + 1)
    assert f"line {begin + 1}" in e.reason


def test_asf_unknown_bone_in_hierarchy(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    h = _hier_line(lines, "lhipjoint")
    lines[h] = _replace_token(lines[h], 1, "lfemurx")
    e = _asf_error(tmp_path, lines, h + 1)
    assert "lfemurx" in e.reason


def test_asf_unknown_parent_in_hierarchy(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    h = _hier_line(lines, "ltibia")
    lines[h] = _replace_token(lines[h], 0, "lshin")
    e = _asf_error(tmp_path, lines, h + 1)
    assert "lshin" in e.reason


@pytest.mark.parametrize(
    ("field", "index", "token"),
    [("length", 1, "abc"), ("length", 1, "nan"), ("direction", 2, "x"), ("direction", 1, "1e999")],
)
def test_asf_non_numeric_field(
    tmp_path: Path, asf_lines: list[str], field: str, index: int, token: str
) -> None:
    lines = list(asf_lines)
    i = _field(lines, "rtibia", field)
    lines[i] = _replace_token(lines[i], index, token)
    e = _asf_error(tmp_path, lines, i + 1)
    assert field in e.reason


def test_asf_direction_with_two_numbers(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    i = _field(lines, "lhumerus", "direction")
    lines[i] = " ".join(lines[i].split()[:3])
    e = _asf_error(tmp_path, lines, i + 1)
    assert "needs 3 numbers, found 2" in e.reason


@pytest.mark.parametrize(
    ("field", "token", "value", "expected"),
    [
        ("dof", 2, "rw", "'rw'"),
        *[("dof", 1, t, "translational") for t in ("tx", "ty", "tz", "l")],
        ("dof", 3, "rx", "twice"),
        *[("axis", 4, order, repr(order)) for order in ("XXZ", "XY", "XYZW", "ABC")],
    ],
)
def test_asf_bad_lfemur_field(
    tmp_path: Path, asf_lines: list[str], field: str, token: int, value: str, expected: str
) -> None:
    """A bad dof (unknown, translational, repeated) or axis order of lfemur, at its line."""
    lines = list(asf_lines)
    i = _field(lines, "lfemur", field)
    lines[i] = _replace_token(lines[i], token, value)
    e = _asf_error(tmp_path, lines, i + 1)
    assert expected in e.reason


def test_asf_bad_root_axis_order(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    r = next(i for i, raw in enumerate(lines) if raw.strip() == ":root")
    i = next(j for j in range(r, len(lines)) if lines[j].split()[:1] == ["axis"])
    lines[i] = _replace_token(lines[i], 1, "XXZ")
    e = _asf_error(tmp_path, lines, i + 1)
    assert "'XXZ'" in e.reason


def test_asf_bad_root_order(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    r = next(i for i, raw in enumerate(lines) if raw.strip() == ":root")
    i = next(j for j in range(r, len(lines)) if lines[j].split()[:1] == ["order"])
    lines[i] = _replace_token(lines[i], 6, "RX")
    _asf_error(tmp_path, lines, i + 1)


def test_asf_duplicate_bone_name(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    begin, _ = _bone_block(lines, "rfemur")
    i = next(j for j in range(begin, len(lines)) if lines[j].split() == ["name", "rfemur"])
    lines[i] = lines[i].replace("rfemur", "lfemur")
    e = _asf_error(tmp_path, lines, begin + 1)  # the block of the second definition
    assert "lfemur" in e.reason and "twice" in e.reason


def test_asf_bone_not_reachable_from_root(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    h = _hier_line(lines, "root")
    assert lines[h].split() == ["root", "lhipjoint", "rhipjoint", "lowerback"]
    lines[h] = "    root rhipjoint lowerback"
    p = _write(tmp_path / "07.asf", lines)
    e = _raises(read_asf, p)
    assert isinstance(e, MocapFormatError)
    hierarchy_start = next(i for i, raw in enumerate(lines) if raw.strip() == ":hierarchy")
    # a whole-hierarchy check: the file's end, the ':hierarchy' line or the root's line are all fair
    _check(e, p, e.line)
    assert e.line in (len(lines), hierarchy_start + 1, h + 1)
    assert "lhipjoint" in e.reason and "reachable" in e.reason


def test_asf_hierarchy_cycle(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    end = len(lines) - 1
    assert lines[end].strip() == "end"
    lines.insert(end, "    ltoes lhipjoint")  # lhipjoint now has two parents
    p = _write(tmp_path / "07.asf", lines)
    e = _raises(read_asf, p)
    assert isinstance(e, MocapFormatError)
    _check(e, p, e.line)
    assert e.line in (len(lines), end + 1)


@pytest.mark.parametrize("drop", [1, 2])
def test_asf_limits_count_mismatch(tmp_path: Path, asf_lines: list[str], drop: int) -> None:
    lines = list(asf_lines)
    lim = _field(lines, "lhumerus", "limits")
    del lines[lim + 1 : lim + 1 + drop]
    e = _asf_error(tmp_path, lines, lim + 1)
    assert f"needs 6 numbers, found {6 - 2 * drop}" in e.reason


def test_asf_limits_extra_line(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    lim = _field(lines, "ltibia", "limits")
    lines.insert(lim + 1, "           (-1.0 1.0)")
    e = _asf_error(tmp_path, lines, lim + 1)
    assert "needs 2 numbers, found 4" in e.reason


def test_asf_unknown_section_and_field(tmp_path: Path, asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    i = _field(lines, "lradius", "length")
    lines.insert(i, "     colour red")
    _asf_error(tmp_path, lines, i + 1)
    lines = [*asf_lines[:3], ":skin", *asf_lines[3:]]
    _asf_error(tmp_path, lines, 4)


@pytest.mark.parametrize("token", ["0", "-0.45", "abc"])
def test_asf_bad_length_unit(tmp_path: Path, asf_lines: list[str], token: str) -> None:
    lines = list(asf_lines)
    i = next(j for j, raw in enumerate(lines) if raw.split()[:1] == ["length"])  # the ':units' length
    lines[i] = _replace_token(lines[i], 1, token)
    _asf_error(tmp_path, lines, i + 1)


def test_asf_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "07.asf"
    _check(_raises(read_asf, p), p, None)


def test_asf_parse_without_path(asf_lines: list[str]) -> None:
    lines = list(asf_lines)
    i = _field(lines, "lfemur", "dof")
    lines[i] = _replace_token(lines[i], 2, "rw")
    e = _raises(parse_asf, "\n".join(lines))
    assert isinstance(e, MocapFormatError) and e.path is None and e.line == i + 1
    assert str(e).startswith(f"<input>:{i + 1}: ")


# ---------------------------------------------------------------------------------------------------
# BVH


def _bvh_error(tmp_path: Path, lines: list[str], line: int | None) -> MocapFormatError:
    p = _write(tmp_path / "07_01.bvh", lines)
    e = _check(_raises(read_bvh, p), p, line)
    # validate_bvh_text, on the text alone, reports the same line
    e2 = _raises(validate_bvh_text, "\n".join(lines), str(p))
    assert str(e2) == str(e)
    return e


def test_bvh_truncated_frames(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = bvh_lines[:-3]
    e = _bvh_error(tmp_path, lines, len(lines))  # the last frame line
    assert f"Frames: {BVH_FRAMES}" in e.reason and f"{BVH_FRAMES - 3} frame lines" in e.reason


def test_bvh_truncated_mid_line(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    lines[-1] = lines[-1][: len(lines[-1]) // 2].rstrip()
    e = _bvh_error(tmp_path, lines, len(lines))
    assert "values" in e.reason


def test_bvh_truncated_before_motion(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = bvh_lines[: _bvh_index(bvh_lines, "MOTION")]
    e = _bvh_error(tmp_path, lines, len(lines))
    assert "MOTION" in e.reason


def test_bvh_unknown_channel(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    i = [j for j, raw in enumerate(lines) if raw.split()[:1] == ["CHANNELS"]][3]
    lines[i] = lines[i].replace("Xrotation", "Wrotation")
    e = _bvh_error(tmp_path, lines, i + 1)
    assert "'Wrotation'" in e.reason


def test_bvh_position_channels_on_a_joint(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    i = [j for j, raw in enumerate(lines) if raw.split()[:1] == ["CHANNELS"]][2]
    lines[i] = lines[i].replace("Xrotation", "Xposition")
    _bvh_error(tmp_path, lines, i + 1)


def test_bvh_channel_count_mismatch(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    i = [j for j, raw in enumerate(lines) if raw.split()[:1] == ["CHANNELS"]][1]
    lines[i] = lines[i].replace("CHANNELS 3", "CHANNELS 4")
    _bvh_error(tmp_path, lines, i + 1)


@pytest.mark.parametrize("token", ["abc", "nan", "inf", "1e999", "--1"])
def test_bvh_bad_frame_value(tmp_path: Path, bvh_lines: list[str], token: str) -> None:
    lines = list(bvh_lines)
    i = _bvh_index(lines, "Frame Time:") + 7  # the 7th frame line
    lines[i] = _replace_token(lines[i], 10, token)
    e = _bvh_error(tmp_path, lines, i + 1)
    assert repr(token) in e.reason


def test_bvh_frame_line_missing_a_value(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    i = _bvh_index(lines, "Frame Time:") + 4
    n = len(lines[i].split())
    lines[i] = " ".join(lines[i].split()[:-1])
    e = _bvh_error(tmp_path, lines, i + 1)
    assert f"{n - 1} values" in e.reason and str(n) in e.reason


def test_bvh_frame_line_extra_value(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    i = _bvh_index(lines, "Frame Time:") + 1
    lines[i] += " 0.0"
    _bvh_error(tmp_path, lines, i + 1)


def test_bvh_missing_closing_brace(tmp_path: Path, bvh_lines: list[str]) -> None:
    m = _bvh_index(bvh_lines, "MOTION")
    i = max(j for j in range(m) if bvh_lines[j].strip() == "}")
    lines = bvh_lines[:i] + bvh_lines[i + 1 :]
    e = _bvh_error(tmp_path, lines, m)  # MOTION moved up one line; 1-based that is m
    assert "MOTION" in e.reason


def test_bvh_extra_closing_brace(tmp_path: Path, bvh_lines: list[str]) -> None:
    m = _bvh_index(bvh_lines, "MOTION")
    lines = [*bvh_lines[:m], "}", *bvh_lines[m:]]
    e = _bvh_error(tmp_path, lines, m + 1)
    assert "unmatched" in e.reason


def test_bvh_missing_opening_brace(tmp_path: Path, bvh_lines: list[str]) -> None:
    i = [j for j, raw in enumerate(bvh_lines) if raw.strip() == "{"][4]
    lines = bvh_lines[:i] + bvh_lines[i + 1 :]
    e = _bvh_error(tmp_path, lines, i + 1)  # the OFFSET line that took the brace's place
    assert "'{'" in e.reason


def test_bvh_missing_offset(tmp_path: Path, bvh_lines: list[str]) -> None:
    i = [j for j, raw in enumerate(bvh_lines) if raw.split()[:1] == ["OFFSET"]][5]
    lines = bvh_lines[:i] + bvh_lines[i + 1 :]
    nxt = next(j for j in range(i, len(lines)) if lines[j].split()[:1] in (["JOINT"], ["End"], ["}"]))
    _bvh_error(tmp_path, lines, nxt + 1)


def test_bvh_missing_motion_keyword(tmp_path: Path, bvh_lines: list[str]) -> None:
    m = _bvh_index(bvh_lines, "MOTION")
    lines = bvh_lines[:m] + bvh_lines[m + 1 :]
    e = _bvh_error(tmp_path, lines, m + 1)  # 'Frames:' is now where MOTION was
    assert "Frames:" in e.reason


@pytest.mark.parametrize("value", ["0", "-3", "abc", "2.5", ""])
def test_bvh_bad_frames_count(tmp_path: Path, bvh_lines: list[str], value: str) -> None:
    lines = list(bvh_lines)
    i = _bvh_index(lines, "Frames:")
    lines[i] = f"Frames: {value}".rstrip()
    e = _bvh_error(tmp_path, lines, i + 1)
    assert "Frames" in e.reason


@pytest.mark.parametrize("value", ["0", "-0.01", "abc", "nan", "inf", "", "0.01 0.02"])
def test_bvh_bad_frame_time(tmp_path: Path, bvh_lines: list[str], value: str) -> None:
    lines = list(bvh_lines)
    i = _bvh_index(lines, "Frame Time:")
    lines[i] = f"Frame Time: {value}".rstrip()
    e = _bvh_error(tmp_path, lines, i + 1)
    assert "Frame Time" in e.reason


def test_bvh_missing_frame_time(tmp_path: Path, bvh_lines: list[str]) -> None:
    i = _bvh_index(bvh_lines, "Frame Time:")
    lines = bvh_lines[:i] + bvh_lines[i + 1 :]
    _bvh_error(tmp_path, lines, i + 1)  # the first frame line stands where 'Frame Time:' belongs


def test_bvh_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "nope.bvh"
    _check(_raises(read_bvh, p), p, None)


@pytest.mark.parametrize(
    ("marker", "replacement"),
    [("Frame Time:", "Frame Time: 1e-320"), ("Frames:", "Frames: \u00b2")],
    ids=["subnormal_frame_time", "frames_non_decimal_digit"],
)
def test_bvh_header_bugs(tmp_path: Path, bvh_lines: list[str], marker: str, replacement: str) -> None:
    lines = list(bvh_lines)
    i = _bvh_index(lines, marker)
    lines[i] = replacement
    p = _write(tmp_path / "07_01.bvh", lines)
    _check(_raises(read_bvh, p), p, i + 1)


def test_bvh_duplicate_joint_name(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    i = next(j for j, raw in enumerate(lines) if raw.split() == ["JOINT", "rfemur"])
    lines[i] = lines[i].replace("rfemur", "lfemur")
    p = _write(tmp_path / "07_01.bvh", lines)
    _check(_raises(read_bvh, p), p, i + 1)


def test_bvh_latin1_joint_name(tmp_path: Path, bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    i = next(j for j, raw in enumerate(lines) if raw.split() == ["JOINT", "lfemur"])
    lines[i] = lines[i].replace("lfemur", "lf\u00e9mur")
    p = _write(tmp_path / "07_01.bvh", lines)  # latin-1, as the library reads it
    # pybvh reads in the locale's encoding, so non-ASCII names are refused up front, with their line
    with pytest.raises(MocapFormatError, match="ASCII") as e:
        read_bvh(p)
    assert e.value.line == i + 1 and e.value.path == str(p)


def test_bvh_round_trip_is_sane(tmp_path: Path, bvh_lines: list[str]) -> None:
    m = read_bvh(_write(tmp_path / "07_01.bvh", bvh_lines))
    assert m.n_frames == BVH_FRAMES
    assert np.all(np.isfinite(m.rotations)) and np.all(np.isfinite(m.root_positions))


# ---------------------------------------------------------------------------------------------------
# dataset


def test_dataset_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"no \.amc or \.bvh"):
        load_dataset(tmp_path)


def test_dataset_amc_without_asf(tmp_path: Path, short_amc: list[str]) -> None:
    _write(tmp_path / "07_01.amc", short_amc)
    with pytest.raises(DatasetError, match=r"no \.asf"):
        load_dataset(tmp_path)


def test_dataset_nonexistent_folder(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(tmp_path / "missing")


def test_dataset_a_file_not_a_folder(tmp_path: Path, short_amc: list[str]) -> None:
    p = _write(tmp_path / "07_01.amc", short_amc)
    with pytest.raises(DatasetError):
        load_dataset(p)


def test_dataset_no_folder_given(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MOTIONMANIFOLD_DATA", raising=False)
    with pytest.raises(DatasetError, match="MOTIONMANIFOLD_DATA"):
        load_dataset(None)


def test_dataset_broken_trial_names_it(tmp_path: Path, asf_lines: list[str], short_amc: list[str]) -> None:
    _write(tmp_path / "07.asf", asf_lines)
    _write(tmp_path / "07_01.amc", short_amc)
    starts = _frame_starts(short_amc)
    bad = tmp_path / "07_02.amc"
    _write(bad, short_amc[: starts[30] + 3])
    e = _check(_raises(load_dataset, tmp_path), bad, starts[30] + 1)
    assert "lacks" in e.reason


def test_dataset_duplicate_trial_name(tmp_path: Path, asf_lines: list[str], short_amc: list[str]) -> None:
    _write(tmp_path / "07.asf", asf_lines)
    p = _write(tmp_path / "07_01.amc", short_amc)
    write_bvh(read_amc(p, read_asf(tmp_path / "07.asf")).slice(0, 5), tmp_path / "07_01.bvh")
    with pytest.raises(DatasetError, match="07_01"):
        load_dataset(tmp_path)


# ---------------------------------------------------------------------------------------------------
# CLI


@pytest.fixture(scope="module")
def cli_env(data_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["MOTIONMANIFOLD_DATA"] = str(data_dir)
    env.pop("PYTHONWARNINGS", None)
    return env


def _cli(env: dict[str, str], *args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "motionmanifold", *map(str, args)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _assert_user_error(r: subprocess.CompletedProcess[str]) -> str:
    """Exit code 2, exactly one stderr line 'motionmanifold: error: ...', no traceback; returns it."""
    assert "Traceback" not in r.stdout + r.stderr, r.stderr
    assert r.returncode == 2, (r.returncode, r.stderr)
    err = r.stderr.splitlines()
    assert len(err) == 1, r.stderr
    assert err[0].startswith("motionmanifold: error: "), err[0]
    return err[0]


def test_cli_convert_truncated_amc(
    tmp_path: Path, cli_env: dict[str, str], data_dir: Path, short_amc: list[str]
) -> None:
    src = tmp_path / "in" / "07_01.amc"
    src.parent.mkdir()
    starts = _frame_starts(short_amc)
    _write(src, short_amc[: starts[25] + 6])
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    r = _cli(cli_env, "convert", src, "--asf", data_dir / "07.asf", "-o", out_dir / "07_01.bvh")
    msg = _assert_user_error(r)
    assert f"{src}:{starts[25] + 1}: " in msg
    assert list(out_dir.iterdir()) == []  # neither the output nor a temp file is left behind


def test_cli_convert_bad_bvh(tmp_path: Path, cli_env: dict[str, str], bvh_lines: list[str]) -> None:
    lines = list(bvh_lines)
    i = _bvh_index(lines, "Frame Time:") + 3
    lines[i] = _replace_token(lines[i], 0, "x")
    src = _write(tmp_path / "in.bvh", lines)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    msg = _assert_user_error(_cli(cli_env, "convert", src, "-o", out_dir / "o.bvh", "--fps", "60"))
    assert f"{src}:{i + 1}: " in msg
    assert list(out_dir.iterdir()) == []


def test_cli_convert_ok_leaves_only_output(
    tmp_path: Path, cli_env: dict[str, str], data_dir: Path, short_amc: list[str]
) -> None:
    src = _write(tmp_path / "07_01.amc", short_amc)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    r = _cli(cli_env, "convert", src, "--asf", data_dir / "07.asf", "-o", out_dir / "o.bvh", "--fps", "60")
    assert r.returncode == 0, r.stderr
    assert [p.name for p in out_dir.iterdir()] == ["o.bvh"]
    assert read_bvh(out_dir / "o.bvh").n_frames == 30


def test_cli_summary_empty_folder(tmp_path: Path, cli_env: dict[str, str]) -> None:
    msg = _assert_user_error(_cli(cli_env, "summary", tmp_path))
    assert str(tmp_path) in msg


def test_cli_summary_env_folder_missing(tmp_path: Path, cli_env: dict[str, str]) -> None:
    env = {**cli_env, "MOTIONMANIFOLD_DATA": str(tmp_path / "missing")}
    _assert_user_error(_cli(env, "summary", "--json"))


def test_cli_convert_non_bvh_output(
    tmp_path: Path, cli_env: dict[str, str], data_dir: Path, short_amc: list[str]
) -> None:
    src = _write(tmp_path / "07_01.amc", short_amc)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    msg = _assert_user_error(
        _cli(cli_env, "convert", src, "--asf", data_dir / "07.asf", "-o", out_dir / "o.txt")
    )
    assert "o.txt" in msg
    assert list(out_dir.iterdir()) == []


def test_cli_convert_missing_input(tmp_path: Path, cli_env: dict[str, str], data_dir: Path) -> None:
    src = tmp_path / "07_99.amc"
    msg = _assert_user_error(
        _cli(cli_env, "convert", src, "--asf", data_dir / "07.asf", "-o", tmp_path / "o.bvh")
    )
    assert str(src) in msg
    assert not (tmp_path / "o.bvh").exists()


def test_cli_unknown_option(cli_env: dict[str, str]) -> None:
    r = _cli(cli_env, "summary", "--no-such-option")
    assert r.returncode == 2
    assert "Traceback" not in r.stdout + r.stderr


def test_cli_convert_output_is_a_directory(
    tmp_path: Path, cli_env: dict[str, str], data_dir: Path, short_amc: list[str]
) -> None:
    src = _write(tmp_path / "07_01.amc", short_amc)
    out = tmp_path / "out.bvh"
    out.mkdir()
    _assert_user_error(_cli(cli_env, "convert", src, "--asf", data_dir / "07.asf", "-o", out))
    assert list(tmp_path.glob(".out.bvh.*")) == []
