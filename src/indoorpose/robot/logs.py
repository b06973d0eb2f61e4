"""Command files and pulse logs of seed 002 (section 4, Listings 1 and 2) [LCAV2017].

Command file (Listing 2): one ``TIME COMMAND`` per line, TIME in seconds from the start
(non-decreasing), COMMAND one of ``f`` (forward), ``b`` (backward), ``r`` (right rotation), ``l``
(left rotation), ``s`` (stop), ``end``. Blank lines and ``#`` comments are ignored. A file without
``end`` ends at its last line.

Pulse log (Listing 1): for every command a line with the command, then a line with the two
cumulative encoder readings ``LEFT RIGHT`` (integers) taken when the next command was sent.
Optionally a third number on the readings line is the time stamp in seconds (written by
:func:`write_pulse_log` when known; the seed's log has none).

Errors name the file and the line.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from indoorpose._io import FileFormatError, atomic_write_text, excerpt
from indoorpose._io.text_files import read_text

__all__ = ["COMMANDS", "MAX_COMMAND_TIME_S", "Command", "PulseRecord", "parse_commands", "read_command_file",
           "read_pulse_log",
           "write_pulse_log"]

COMMANDS = ("f", "b", "r", "l", "s", "end")
#: latest command time a command file may give, seconds (a day)
MAX_COMMAND_TIME_S = 86_400.0


@dataclass(frozen=True)
class Command:
    """One timed command: ``time_s`` seconds from the start, ``name`` in :data:`COMMANDS`."""

    time_s: float
    name: str


@dataclass(frozen=True)
class PulseRecord:
    """A command and the cumulative encoder readings logged after it (seed Listing 1)."""

    command: str
    left: int
    right: int
    time_s: float | None = None


def parse_commands(text: str, source: str = "<commands>") -> list[Command]:
    """Parse command-file text (see the module notes); errors name ``source`` and the line."""
    out: list[Command] = []
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise FileFormatError(f"{source}: line {n}: expected 'TIME COMMAND', got {excerpt(raw.strip())}")
        try:
            t = float(parts[0])
        except ValueError:
            raise FileFormatError(f"{source}: line {n}: time {excerpt(parts[0])} is not a number") from None
        if not 0 <= t <= MAX_COMMAND_TIME_S:
            raise FileFormatError(f"{source}: line {n}: time must be between 0 and {MAX_COMMAND_TIME_S:g} s "
                                  f"(a day), got {excerpt(parts[0])}")
        cmd = parts[1].lower()
        if cmd not in COMMANDS:
            raise FileFormatError(f"{source}: line {n}: unknown command {excerpt(parts[1])} (expected one of "
                                  f"{', '.join(COMMANDS)})")
        if out and t < out[-1].time_s:
            raise FileFormatError(f"{source}: line {n}: time {t:g} s goes backwards (previous command at "
                                  f"{out[-1].time_s:g} s)")
        if out and out[-1].name == "end":
            raise FileFormatError(f"{source}: line {n}: command after 'end'")
        out.append(Command(t, cmd))
    if not out:
        raise FileFormatError(f"{source}: no commands")
    return out


def read_command_file(path: str | os.PathLike) -> list[Command]:
    """Read a command file (Listing 2)."""
    return parse_commands(read_text(path, "command file"), os.fspath(path))


def read_pulse_log(path: str | os.PathLike) -> list[PulseRecord]:
    """Read a pulse log (Listing 1): command lines each followed by ``LEFT RIGHT [TIME]``."""
    src = os.fspath(path)
    lines = [(n, ln.split("#", 1)[0].strip()) for n, ln in enumerate(read_text(path, "pulse log").splitlines(), 1)]
    lines = [(n, ln) for n, ln in lines if ln]
    out: list[PulseRecord] = []
    i = 0
    while i < len(lines):
        n, cmd = lines[i]
        if cmd.lower() not in COMMANDS:
            raise FileFormatError(f"{src}: line {n}: expected a command ({', '.join(COMMANDS)}), got {excerpt(cmd)}")
        if i + 1 >= len(lines):
            raise FileFormatError(f"{src}: line {n}: command {excerpt(cmd)} has no encoder readings after it")
        m, nums = lines[i + 1]
        parts = nums.split()
        if len(parts) not in (2, 3):
            raise FileFormatError(f"{src}: line {m}: expected 'LEFT RIGHT [TIME]' encoder readings, got "
                                  f"{excerpt(nums)}")
        try:
            left, right = int(parts[0]), int(parts[1])
        except ValueError:
            raise FileFormatError(f"{src}: line {m}: encoder readings must be integers, got {excerpt(nums)}") from None
        t = None
        if len(parts) == 3:
            try:
                t = float(parts[2])
            except ValueError:
                raise FileFormatError(f"{src}: line {m}: time {excerpt(parts[2])} is not a number") from None
            if not math.isfinite(t):
                raise FileFormatError(f"{src}: line {m}: time must be a finite number of seconds, got "
                                      f"{excerpt(parts[2])}")
            if out and out[-1].time_s is not None and t < out[-1].time_s:
                raise FileFormatError(f"{src}: line {m}: time {t:g} s goes backwards")
        out.append(PulseRecord(cmd.lower(), left, right, t))
        i += 2
    if not out:
        raise FileFormatError(f"{src}: no records")
    return out


def write_pulse_log(path: str | os.PathLike, records: list[PulseRecord]) -> None:
    """Write a pulse log (Listing 1 layout, tab-separated, time stamps when known), atomically."""
    lines = []
    for r in records:
        lines.append(r.command)
        lines.append(f"{r.left}\t{r.right}" + ("" if r.time_s is None else f"\t{r.time_s:.3f}"))
    atomic_write_text(path, "\n".join(lines) + "\n")
