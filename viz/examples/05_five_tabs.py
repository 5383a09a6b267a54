"""Five browser tabs at once: time to ready and the server's memory before, during and after.

    python3 viz/examples/05_five_tabs.py [--tabs 5] [--workspace DIR]

Starts ``cdpr-ws view --port 0`` on 127.0.0.1 as a subprocess, reads its resident
memory (VmRSS of /proc/PID/status), opens ``--tabs`` tabs at once in headless Debian
chromium (every request to a host other than 127.0.0.1 aborted) and times each until it
is ready (its 8-row cable table is filled, so its session is built and its first
tensions shown). Every tab then ticks the sfw layer and plans a release. The tabs are
closed, and the memory read again once it has settled. Prints one line per figure;
docs/viewer.md ("Load and memory") quotes a run.
"""

from __future__ import annotations

import argparse
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import urlparse

from cdpr_ws_viz.util import CHROMIUM, CHROMIUM_ARGS


def _local_only(route) -> None:
    if urlparse(route.request.url).hostname in ("127.0.0.1", None):
        route.continue_()
    else:
        route.abort()


def rss_mb(pid: int) -> float:
    """Resident memory of process ``pid`` [MB]."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for process {pid}")


def run(tabs: int, workspace: Path | None, rounds: int) -> list[dict]:
    from playwright.sync_api import sync_playwright

    cmd = [sys.executable, "-m", "cdpr_ws", "view", "--host", "127.0.0.1", "--port", "0"]
    if workspace is not None:
        cmd += ["--workspace", str(workspace)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    results: list[dict] = []
    try:
        url = None
        for line in proc.stdout:
            m = re.search(r"at (http://127\.0\.0\.1:\d+) ", line)
            if m:
                url = m.group(1)
                break
        if url is None:
            raise SystemExit("the viewer printed no URL")
        time.sleep(2.0)
        start = rss_mb(proc.pid)
        with sync_playwright() as pw:
            for k in range(rounds):
                out = _round(url, proc.pid, tabs, workspace is not None, pw)
                out.update(round=k + 1, tabs=tabs, start_mb=start)
                results.append(out)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return results


def _round(url: str, pid: int, tabs: int, layer: bool, pw) -> dict:
    out: dict = {"rss_before_mb": rss_mb(pid)}
    with tempfile.TemporaryDirectory() as profile:
        ctx = pw.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            headless=True,
            args=list(CHROMIUM_ARGS),
            viewport={"width": 1400, "height": 900},
        )
        try:
            ctx.route("**/*", _local_only)
            t0 = time.perf_counter()
            pages = [ctx.new_page() for _ in range(tabs)]
            for p in pages:
                p.goto(url, wait_until="commit")
            ready = []
            for p in pages:
                p.locator("table.cdpr-cable-table tbody tr").nth(7).wait_for(timeout=300000)
                ready.append(time.perf_counter() - t0)
            out["ready_s"] = ready
            out["rss_ready_mb"] = rss_mb(pid)
            for p in pages:
                if layer:
                    p.get_by_role("tab", name="Workspace").click()
                    p.get_by_text("sfw", exact=True).first.click()
                p.get_by_role("tab", name="Release").click()
                p.get_by_text("Plan release at the current pose").click()
            for p in pages:
                p.get_by_text("polygon area").wait_for(timeout=300000)
            out["used_s"] = time.perf_counter() - t0
            out["rss_used_mb"] = rss_mb(pid)
            for p in pages:
                p.close()
        finally:
            ctx.close()
        time.sleep(10.0)  # the server notices the closed sockets and drops the sessions
        out["rss_after_mb"] = rss_mb(pid)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tabs", type=int, default=5)
    parser.add_argument("--workspace", type=Path, default=None, help="a saved workspace")
    parser.add_argument("--rounds", type=int, default=2, help="open and close the tabs N times")
    args = parser.parse_args()
    for r in run(args.tabs, args.workspace, args.rounds):
        print(f"round {r['round']}: {r['tabs']} tabs")
        print("  ready after [s]: " + ", ".join(f"{t:.1f}" for t in r["ready_s"]))
        print(f"  all tabs used (sfw layer, release planned) after {r['used_s']:.1f} s")
        print(
            f"  server RSS [MB]: before {r['rss_before_mb']:.0f}, tabs ready "
            f"{r['rss_ready_mb']:.0f}, tabs used {r['rss_used_mb']:.0f}, tabs closed "
            f"{r['rss_after_mb']:.0f} ({100.0 * (r['rss_after_mb'] / r['start_mb'] - 1.0):+.0f} % "
            "of the level before the first round)"
        )


if __name__ == "__main__":
    main()
