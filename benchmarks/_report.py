"""The one way a benchmark publishes: print its section with the command and the machine, and with ``--write``
replace that ``## title`` section of a docs/ page, leaving the rest of the page alone."""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import re
import shlex
import sys
from pathlib import Path

import torch

from lvspc_core.contracts.safe_io import atomic_write_bytes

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
    """One sentence naming the CPU, GPU, torch (and its threads), OpenMP's wait policy, Python and the date."""
    gpu = f", GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ", no GPU"
    return (
        f"Machine: {cpu_name()}, {os.cpu_count()} cores{gpu}; torch {torch.__version__} "
        f"({torch.get_num_threads()} threads, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}); "
        f"Python {platform.python_version()}; {_dt.date.today().isoformat()}."
    )


def command_line() -> str:
    """The command that reruns this benchmark with the arguments it was given."""
    return f"./dev python -m benchmarks.{Path(sys.argv[0]).stem} {shlex.join(sys.argv[1:])}".rstrip()



def parse_args(parser: argparse.ArgumentParser, threads: int) -> argparse.Namespace:
    """Add ``--threads``, ``--seed`` and ``--write`` to a benchmark's own options, parse them, and fix torch's
    intra-op threads (0: torch's default) before anything is timed."""
    parser.add_argument("--threads", type=int, default=threads, help="torch intra-op threads (0: torch's default)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true", help="record the result in docs/performance.md")
    args = parser.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    return args


def write_section(title: str, body: str, file: str | Path) -> Path:
    """Replace (or append) the ``## title`` section of docs/<file>, leaving the rest."""
    path = DOCS / file
    text = path.read_text() if path.exists() else f"# {path.name.removesuffix('.md').capitalize()}\n"
    block = f"## {title}\n\n{body.strip()}\n"
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _m: block + "\n", text, count=1)
    else:
        text = text.rstrip() + "\n\n" + block
    atomic_write_bytes(path, (text.rstrip() + "\n").encode())
    return path


def publish(title: str, lines: list[str], file: str, load_before: float, write: bool) -> str:
    """Print ``lines`` with the command, the machine and its 1-minute load average before and after (other
    work on the machine makes wall-clock times noisy); with ``write``, replace ``## title`` in docs/<file>."""
    footer = [
        "",
        f"Command: `{command_line()}`",
        "",
        f"{machine_line()} 1-minute load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after.",
    ]
    body = "\n".join([*lines, *footer])
    print(body)
    if write:
        print(f"wrote the '## {title}' section of {write_section(title, body, file)}")
    return body
