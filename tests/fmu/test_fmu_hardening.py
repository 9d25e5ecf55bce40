"""Hostile and broken FMU archives: nothing is written, compiled or loaded outside the extraction folder,
decompression bombs are refused, and a bad binary gives an ``FMUError`` naming the FMU, never a crash.

Crash candidates (a truncated ELF killed the interpreter with SIGBUS inside ``dlopen``) run in a child
process with a timeout.  The archives are built here from the test models in ``tests/fmu/c``.
"""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import rewrite_fmu as _rewrite

from gpsafe.fmu import FMUError, FMUPlant, safe_extract
from gpsafe.fmu._common import compiler

BALL = {"inputs": [], "outputs": ["h", "v"]}


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _binary_member(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as zf:
        return next(n for n in zf.namelist() if n.startswith("binaries/"))


# -- defect 2: paths derived from the archive ------------------------------------------------------


def test_sources_only_fmu_builds_and_matches_the_binary_one(test_fmu, tmp_path):
    """Positive control for the confinement checks: the legitimate sources build is accepted."""
    runs = []
    for kw in ({"binary": True}, {"binary": False, "sources": True}):
        with FMUPlant(test_fmu("bouncing_ball", **kw), **BALL, extract_dir=tmp_path / str(len(runs))) as p:
            p.reset()
            runs.append([p.advance([], 0.1) for _ in range(6)])
    np.testing.assert_allclose(runs[0], runs[1], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("ident", ["../evil", "a/b", "x.so", "evil;rm", "", "1abc", "../../tmp/gpsafe_evil"])
def test_model_identifier_must_be_a_c_identifier(test_fmu, tmp_path, ident):
    src = test_fmu("bouncing_ball", binary=False, sources=True)
    work = tmp_path / "work"
    work.mkdir()
    bad = _rewrite(
        src,
        work / "ident.fmu",
        edit=lambda d: d.replace(b'modelIdentifier="bouncing_ball"', f'modelIdentifier="{ident}"'.encode()),
    )
    before = _listing(tmp_path)
    with pytest.raises(FMUError, match=r"ident\.fmu: modelIdentifier .* is not a plain C identifier"):
        FMUPlant(bad, **BALL, extract_dir=work / "x")
    assert _listing(tmp_path) == before  # nothing extracted, built or written anywhere


def _with_source_entry(src: Path, dst: Path, entry: str) -> Path:
    return _rewrite(
        src, dst, edit=lambda d: d.replace(b'<File name="core.c"/>', f'<File name="{entry}"/>'.encode())
    )


@pytest.mark.parametrize("kind", ["absolute", "dotdot", "backslash"])
def test_source_files_are_confined_to_sources(test_fmu, tmp_path, kind):
    host = tmp_path / "host_file.c"  # a host file that must never be compiled into the binary
    host.write_text((Path(__file__).parent / "c" / "core.c").read_text())
    entry = {"absolute": str(host), "dotdot": "../../host_file.c", "backslash": "..\\..\\host_file.c"}[kind]
    bad = _with_source_entry(
        test_fmu("bouncing_ball", binary=False, sources=True), tmp_path / "src.fmu", entry
    )
    with pytest.raises(FMUError, match=r"src\.fmu: SourceFiles entry .*(absolute or '\.\.'|backslash)"):
        FMUPlant(bad, **BALL, extract_dir=tmp_path / "x")
    assert not list(tmp_path.rglob("*.so"))  # nothing was compiled


def test_source_files_symlink_escape_is_refused(test_fmu, tmp_path):
    """A symlink in the extraction folder pointing outside cannot smuggle a host file into the build."""
    host = tmp_path / "outside" / "core.c"
    host.parent.mkdir()
    host.write_text((Path(__file__).parent / "c" / "core.c").read_text())
    src = test_fmu("bouncing_ball", binary=False, sources=True)
    bad = _rewrite(src, tmp_path / "link.fmu", edit=lambda d: d.replace(b'"core.c"', b'"linked.c"'))
    extract = tmp_path / "x"
    (extract / "sources").mkdir(parents=True)
    (extract / "sources" / "linked.c").symlink_to(host)
    with pytest.raises(FMUError, match=r"SourceFiles entry 'linked\.c' resolves to .*outside"):
        FMUPlant(bad, **BALL, extract_dir=extract)
    assert not list(tmp_path.rglob("*.so"))


# -- defect 3: decompression bombs ----------------------------------------------------------------


def test_decompression_bomb_is_refused(test_fmu, tmp_path):
    """8 MiB of zeros deflate to a few KiB: over a lowered cap it is refused before anything is written."""
    bomb = _rewrite(
        test_fmu("bouncing_ball"), tmp_path / "bomb.fmu", add=[("resources/zeros.bin", bytes(8 << 20))]
    )
    assert bomb.stat().st_size < 200_000  # it is a bomb: tiny archive, large content
    with pytest.raises(
        FMUError, match=r"bomb\.fmu: the archive unpacks to \d+ bytes, more than the limit of 4194304"
    ):
        FMUPlant(bomb, **BALL, extract_dir=tmp_path / "x", max_unpacked_bytes=4 << 20)
    assert not (tmp_path / "x").exists()
    with pytest.raises(FMUError, match="more than the limit"):
        safe_extract(bomb, tmp_path / "y", max_unpacked_bytes=4 << 20)
    assert not (tmp_path / "y").exists()
    # under the default cap (1 GiB) the same archive is a legitimate FMU
    with FMUPlant(bomb, **BALL, extract_dir=tmp_path / "z") as p:
        assert p.reset()[0] == 1.0


def _lie_about_size(path: Path, member: str, size: int) -> None:
    """Patch the uncompressed size of ``member`` in its local header and central directory entry."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        off = zf.getinfo(member).header_offset
    assert data[off : off + 4] == b"PK\x03\x04"
    struct.pack_into("<I", data, off + 22, size)
    i = data.find(b"PK\x01\x02")
    while i >= 0:
        n = struct.unpack_from("<H", data, i + 28)[0]
        if data[i + 46 : i + 46 + n].decode() == member:
            struct.pack_into("<I", data, i + 24, size)
        i = data.find(b"PK\x01\x02", i + 4)
    path.write_bytes(data)


def test_lying_member_size_is_refused(test_fmu, tmp_path):
    """A member that declares 10 bytes but inflates to 8 MiB passes the declared-size check; extraction
    never writes past the declared size and the mismatch is an FMUError, not a raw zipfile error."""
    bomb = _rewrite(
        test_fmu("bouncing_ball"), tmp_path / "liar.fmu", add=[("resources/zeros.bin", bytes(8 << 20))]
    )
    _lie_about_size(bomb, "resources/zeros.bin", 10)
    with pytest.raises(
        FMUError, match=r"liar\.fmu: (cannot extract member 'resources/zeros\.bin'|extraction exceeded)"
    ):
        FMUPlant(bomb, **BALL, extract_dir=tmp_path / "x", max_unpacked_bytes=4 << 20)
    written = tmp_path / "x" / "resources" / "zeros.bin"
    assert not written.exists() or written.stat().st_size <= 4 << 20


def test_member_count_is_capped(test_fmu, tmp_path):
    many = _rewrite(
        test_fmu("bouncing_ball"), tmp_path / "many.fmu", add=[(f"resources/{i}", b"") for i in range(300)]
    )
    with pytest.raises(
        FMUError, match=r"many\.fmu: the archive has 30\d members, more than the limit of 100"
    ):
        FMUPlant(many, **BALL, max_members=100)
    for bad in (0, -1, 2.5, True, "10"):
        with pytest.raises(ValueError, match="positive integer"):
            FMUPlant(many, **BALL, max_members=bad)
    with FMUPlant(many, **BALL, max_members=np.int64(1000)) as p:  # numpy integers are integers
        p.reset()


# -- defect 4: the binary -------------------------------------------------------------------------

_CHILD = textwrap.dedent(
    """
    import json, sys
    from gpsafe.fmu import FMUError, FMUPlant
    out = []
    for mode in ("ME", "CS"):
        try:
            FMUPlant(sys.argv[1], inputs=[], outputs=["h", "v"], mode=mode)
            out.append({"error": None})
        except FMUError as exc:
            out.append({"error": "FMUError", "message": str(exc)})
        except BaseException as exc:
            out.append({"error": type(exc).__name__, "message": str(exc)})
    print(json.dumps(out))
    """
)


def _load_in_child(fmu: Path, tmp_path: Path) -> tuple[list[dict], list[str]]:
    """Load ``fmu`` (ME, then CS) in a child with its own TMPDIR; returns its reports and what it left there."""
    tmp = tmp_path / "child_tmp"
    tmp.mkdir(exist_ok=True)
    env = {**os.environ, "TMPDIR": str(tmp)}
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(fmu)], capture_output=True, text=True, timeout=120, env=env
    )
    assert proc.returncode == 0, f"the child died (rc {proc.returncode}): {proc.stderr[-2000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1]), _listing(tmp)


def _other_so(tmp_path: Path) -> bytes:
    """A valid shared library that is not an FMU."""
    c = tmp_path / "notfmu.c"
    c.write_text("int not_an_fmu(void) { return 42; }\n")
    so = tmp_path / "notfmu.so"
    subprocess.run([compiler(), "-shared", "-fPIC", str(c), "-o", str(so)], check=True, timeout=60)
    return so.read_bytes()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ELF checks apply to Linux binaries")
@pytest.mark.parametrize(
    "case, pattern",
    [
        ("truncated", r"truncated or corrupt ELF"),
        ("text", r"not an ELF shared library"),
        ("empty", r"not an ELF shared library"),
        ("header_only", r"truncated or corrupt ELF"),
        ("not_fmi", r"does not export the FMI functions fmi2"),
    ],
)
def test_bad_binary_is_a_clear_error_not_a_crash(test_fmu, tmp_path, case, pattern):
    good = test_fmu("bouncing_ball")
    member = _binary_member(good)
    with zipfile.ZipFile(good) as zf:
        elf = zf.read(member)
    data = {
        "truncated": elf[: len(elf) // 2],
        "text": b"this is not a library\n",
        "empty": b"",
        "header_only": elf[:64],
        "not_fmi": _other_so(tmp_path),
    }[case]
    bad = _rewrite(good, tmp_path / f"{case}.fmu", replace={member: data})
    reports, left = _load_in_child(bad, tmp_path)
    assert left == [], f"temporary files left behind: {left}"
    for report in reports:
        assert report["error"] == "FMUError", report
        assert f"{case}.fmu" in report["message"] and member in report["message"]
        assert re.search(pattern, report["message"]), report["message"]


@pytest.mark.parametrize("version", [2, 3])
def test_guid_mismatch_names_the_fmu(test_fmu, tmp_path, version):
    good = test_fmu("bouncing_ball", version)
    attr = b"guid" if version == 2 else b"instantiationToken"
    bad = _rewrite(
        good, tmp_path / "guid.fmu", edit=lambda d: d.replace(attr + b'="{gpsafe-test', attr + b'="{other')
    )
    reports, left = _load_in_child(bad, tmp_path)
    assert left == []
    for report in reports:
        assert report["error"] == "FMUError", report
        msg = report["message"]
        assert (
            "guid.fmu" in msg and "Instantiate" in msg and ("GUID" in msg or "instantiationToken" in msg)
        ), msg
        assert "wrong" in msg  # the FMU's own log message is quoted


_LOGGER_CHILD = textwrap.dedent(
    """
    import gc, sys
    from fmpy import extract
    from fmpy.fmi2 import FMU2Model
    from gpsafe.fmu import FMUError, FMUPlant
    with FMUPlant(sys.argv[1], inputs=[], outputs=["h", "v"]) as p:
        p.reset()
    del p
    gc.collect()
    # fmpy's default callbacks log through its native proxy: the FMU logs "wrong GUID" here
    fmu = FMU2Model(guid="{other}", unzipDirectory=extract(sys.argv[1]), modelIdentifier="bouncing_ball")
    try:
        fmu.instantiate()
    except Exception as exc:
        print("refused:", exc)
    """
)


def test_closed_plant_leaves_no_dangling_logger(test_fmu):
    """FMUPlant must not install its logger in fmpy's process-wide logger proxy: once the plant is gone,
    the next FMU that logs through fmpy's default callbacks would call freed memory."""
    proc = subprocess.run(
        [sys.executable, "-c", _LOGGER_CHILD, str(test_fmu("bouncing_ball"))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, f"rc {proc.returncode}: {proc.stderr[-2000:]}"
    assert "refused: Failed to instantiate" in proc.stdout and "wrong GUID" in proc.stdout
