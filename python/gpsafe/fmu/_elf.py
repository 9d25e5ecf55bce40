"""A small pure-Python ELF reader: is this file a loadable shared library exporting the FMI functions?

``dlopen`` of a truncated ELF can kill the process (SIGBUS when a mapped segment lies past the end of
the file), and a text file or an unrelated library fails deep inside fmpy.  So before loading,
:func:`check_shared_library` checks the ELF header (magic, class and byte order of this host, shared
object, machine of this host), that the program and section header tables and every segment and
section lie inside the file, and that the dynamic symbol table defines every required symbol.
"""

from __future__ import annotations

import platform
import struct
import sys
from collections.abc import Iterable
from pathlib import Path

from gpsafe.fmu._common import FMUError

__all__ = ["check_shared_library", "dynamic_symbols"]

_ET_DYN = 3
_PT_LOAD, _PT_DYNAMIC = 1, 2
_SHT_NOBITS, _SHT_DYNSYM = 8, 11
_MACHINES = {"x86_64": 62, "amd64": 62, "aarch64": 183, "arm64": 183, "i386": 3, "i686": 3, "ppc64le": 21}
_MACHINES.update({"riscv64": 243, "s390x": 22, "armv7l": 40})


def _host_machine() -> int | None:
    return _MACHINES.get(platform.machine().lower())


class _Reader:
    def __init__(self, what: str, data: bytes) -> None:
        self.what, self.data = what, data
        if len(data) < 16 or data[:4] != b"\x7fELF":
            raise FMUError(f"{what} is not an ELF shared library (no ELF magic; {len(data)} bytes)")
        cls, order = data[4], data[5]
        if cls not in (1, 2) or order not in (1, 2):
            raise FMUError(f"{what}: corrupt ELF header (class {cls}, data encoding {order})")
        self.is64 = cls == 2
        self.end = "<" if order == 1 else ">"
        bits = struct.calcsize("P") * 8
        if (64 if self.is64 else 32) != bits:
            raise FMUError(f"{what} is a {64 if self.is64 else 32}-bit ELF; this Python is {bits}-bit")
        if self.end != ("<" if sys.byteorder == "little" else ">"):
            raise FMUError(f"{what}: ELF byte order differs from this host's")
        hdr = "HHIQQQIHHHHHH" if self.is64 else "HHIIIIIHHHHHH"
        fields = self.unpack(hdr, 16, "ELF header")
        (etype, machine, _v, _entry, self.phoff, self.shoff, _fl, _eh, self.phentsize, self.phnum) = fields[
            :10
        ]
        self.shentsize, self.shnum, self.shstrndx = fields[10:]
        if etype != _ET_DYN:
            raise FMUError(f"{what} is an ELF of type {etype}, not a shared object (ET_DYN = 3)")
        host = _host_machine()
        if host is not None and machine != host:
            raise FMUError(
                f"{what} is built for ELF machine {machine}; this host ({platform.machine()}) is {host}"
            )

    def unpack(self, fmt: str, offset: int, part: str) -> tuple:
        size = struct.calcsize(self.end + fmt)
        if offset < 0 or offset + size > len(self.data):
            raise FMUError(
                f"{self.what}: truncated or corrupt ELF ({part} at byte {offset}+{size} is past the end "
                f"of the {len(self.data)}-byte file)"
            )
        return struct.unpack_from(self.end + fmt, self.data, offset)

    def inside(self, offset: int, size: int, part: str) -> None:
        if offset < 0 or size < 0 or offset + size > len(self.data):
            raise FMUError(
                f"{self.what}: truncated or corrupt ELF ({part} spans bytes {offset}..{offset + size}, "
                f"the file has {len(self.data)})"
            )

    def segments(self) -> None:
        fmt = "IIQQQQQQ" if self.is64 else "IIIIIIII"
        need = struct.calcsize(self.end + fmt)
        if self.phnum == 0:
            raise FMUError(f"{self.what}: ELF without program headers cannot be loaded")
        if self.phentsize < need:
            raise FMUError(f"{self.what}: corrupt ELF (program header entry size {self.phentsize})")
        self.inside(self.phoff, self.phnum * self.phentsize, "program header table")
        for i in range(self.phnum):
            f = self.unpack(fmt, self.phoff + i * self.phentsize, "program header")
            ptype, offset, filesz = (f[0], f[2], f[5]) if self.is64 else (f[0], f[1], f[4])
            if ptype in (_PT_LOAD, _PT_DYNAMIC):
                self.inside(offset, filesz, f"segment {i}")

    def sections(self) -> list[tuple[int, int, int, int, int]]:
        """(type, offset, size, link, entsize) of every section, each checked to lie inside the file."""
        fmt = "IIQQQQIIQQ" if self.is64 else "IIIIIIIIII"
        need = struct.calcsize(self.end + fmt)
        if self.shnum == 0:
            raise FMUError(f"{self.what}: ELF without section headers; its dynamic symbols cannot be checked")
        if self.shentsize < need:
            raise FMUError(f"{self.what}: corrupt ELF (section header entry size {self.shentsize})")
        self.inside(self.shoff, self.shnum * self.shentsize, "section header table")
        out = []
        for i in range(self.shnum):
            f = self.unpack(fmt, self.shoff + i * self.shentsize, "section header")
            stype, offset, size, link, entsize = f[1], f[4], f[5], f[6], f[9]
            if stype != _SHT_NOBITS and stype != 0:
                self.inside(offset, size, f"section {i}")
            out.append((stype, offset, size, link, entsize))
        return out

    def dynamic_symbols(self) -> set[str]:
        secs = self.sections()
        fmt = "IBBHQQ" if self.is64 else "IIIBBH"
        symsize = struct.calcsize(self.end + fmt)
        names: set[str] = set()
        for stype, offset, size, link, entsize in secs:
            if stype != _SHT_DYNSYM:
                continue
            if link >= len(secs):
                raise FMUError(f"{self.what}: corrupt ELF (.dynsym links to section {link})")
            _t, str_off, str_size, _l, _e = secs[link]
            step = entsize or symsize
            if step < symsize:
                raise FMUError(f"{self.what}: corrupt ELF (.dynsym entry size {step})")
            for k in range(size // step):
                f = self.unpack(fmt, offset + k * step, "dynamic symbol")
                if self.is64:
                    st_name, info, other, shndx = f[0], f[1], f[2], f[3]
                else:
                    st_name, info, other, shndx = f[0], f[3], f[4], f[5]
                if shndx == 0 or (info >> 4) not in (1, 2) or (other & 3) not in (0, 3):
                    continue  # undefined, local, or hidden/internal
                if st_name >= str_size:
                    raise FMUError(f"{self.what}: corrupt ELF (symbol name offset past .dynstr)")
                start = str_off + st_name
                stop = self.data.find(b"\0", start, str_off + str_size)
                if stop < 0:
                    raise FMUError(f"{self.what}: corrupt ELF (unterminated symbol name)")
                names.add(self.data[start:stop].decode("utf-8", "replace"))
        return names


def dynamic_symbols(path: str | Path, what: str | None = None) -> set[str]:
    """Names of the symbols a shared library exports (defined, global or weak, default visibility)."""
    p = Path(path)
    reader = _Reader(what or str(p), p.read_bytes())
    reader.segments()
    return reader.dynamic_symbols()


def check_shared_library(path: str | Path, required: Iterable[str], what: str) -> None:
    """Raise :class:`FMUError` (naming ``what``) unless ``path`` is a sound ELF exporting ``required``.

    On a host that does not use ELF (macOS, Windows) only the presence of the file is checked here.
    """
    p = Path(path)
    if not p.is_file():
        raise FMUError(f"{what}: the binary {p} is missing")
    if not sys.platform.startswith("linux"):
        return
    missing = sorted(set(required) - dynamic_symbols(p, what))
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise FMUError(f"{what} does not export the FMI functions {shown} (not an FMU binary?)")
