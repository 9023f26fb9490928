"""Shared by the benchmarks: describe the machine and replace one section of a docs/ markdown file."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import re
import shlex
import sys
from pathlib import Path

import torch

DOCS = Path(__file__).resolve().parent.parent / "docs"


def cpu_name() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_line() -> str:
    """One sentence naming the CPU, GPU, torch (and its threads), Python and today's date."""
    gpu = f", GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ", no GPU"
    return (
        f"Machine: {cpu_name()}, {os.cpu_count()} cores{gpu}; torch {torch.__version__} "
        f"({torch.get_num_threads()} threads); Python {platform.python_version()}; "
        f"{_dt.date.today().isoformat()}."
    )


def shared_footer(command: str, load_before: float, load_after: float) -> list[str]:
    """A section's closing lines: the command that made it and the loaded shared machine it ran on."""
    return [
        "",
        f"Command: `{command}`",
        "",
        f"{machine_line()} Taken on the shared 2-core development machine under load from other work "
        f"(load average {load_before:.1f} before, {load_after:.1f} after): times are noisy, to be rerun quiet.",
    ]


def write_section(title: str, body: str, file: str | Path = "performance.md") -> Path:
    """Replace (or append) the ``## title`` section of docs/<file> (an absolute path: that file), leaving the rest."""
    path = DOCS / file
    text = path.read_text() if path.exists() else f"# {path.name.removesuffix('.md').capitalize()}\n"
    block = f"## {title}\n\n{body.strip()}\n"
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _m: block + "\n", text, count=1)
    else:
        text = text.rstrip() + "\n\n" + block
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.rstrip() + "\n")
    return path


def publish(title: str, lines: list[str], file: str, load_before: float, write: bool) -> str:
    """Print a measured section with its command (this script and its arguments) and machine; with ``write``,
    replace ``## title`` in docs/<file>."""
    command = f"./dev python benchmarks/{Path(sys.argv[0]).name} {shlex.join(sys.argv[1:])}".rstrip()
    body = "\n".join([*lines, *shared_footer(command, load_before, os.getloadavg()[0])])
    print(body)
    if write:
        write_section(title, body, file)
    return body
