"""Real machine limits for the tests: a tiny file system, a read-only folder, a memory limit.

No mocks: a command runs in a subprocess against the real limit.

- Disk full: a tmpfs of a few hundred kB mounted in a private mount namespace
  (`unshare -rm`, no root needed where user namespaces are allowed).  Where
  no tmpfs can be mounted, the file-size limit (RLIMIT_FSIZE; Python ignores
  SIGXFSZ, so a write past it fails with EFBIG) stands in, and the tests say
  which mechanism ran.
- Permission denied: a folder without write permission.  Root ignores
  permissions, so as root the command runs as an unprivileged user mapped by
  `unshare -U --map-user`.
- Out of memory: RLIMIT_AS in the subprocess.
"""

from __future__ import annotations

import functools
import json
import os
import resource
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Run inside the mount namespace: mount the tmpfs, run each step, list the files, copy them out.
_IN_NAMESPACE = textwrap.dedent("""\
    import json, os, resource, shutil, subprocess, sys
    spec = json.loads(sys.argv[1])
    mnt = spec["mount"]
    if spec["mode"] == "tmpfs":
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=" + spec["steps"][0]["size"], "tmpfs", mnt],
                       check=True)
    results = []
    for step in spec["steps"]:
        if spec["mode"] == "tmpfs":
            subprocess.run(["mount", "-o", "remount,size=" + step["size"], mnt], check=True)
            pre = None
        else:
            limit = step["fsize"]
            pre = lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        p = subprocess.run(step["cmd"], capture_output=True, text=True, preexec_fn=pre)
        files = {}
        for root, _, names in os.walk(mnt):
            for n in names:
                path = os.path.join(root, n)
                files[os.path.relpath(path, mnt)] = os.path.getsize(path)
        results.append({"rc": p.returncode, "stderr": p.stderr, "files": files})
        if step.get("copy_to"):
            shutil.copytree(mnt, step["copy_to"], dirs_exist_ok=True)
    print(json.dumps(results))
""")


def env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def pipeline_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "pipeline", *map(str, args)]


@functools.lru_cache(maxsize=1)
def tmpfs_available() -> bool:
    """Can this machine mount a tmpfs in a private mount namespace?"""
    if shutil.which("unshare") is None:
        return False
    probe = Path(f"/tmp/.pipeline-tmpfs-probe-{os.getpid()}")
    probe.mkdir(exist_ok=True)
    try:
        p = subprocess.run(["unshare", "-rm", "mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(probe)],
                           capture_output=True, timeout=30)
        return p.returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False
    finally:
        probe.rmdir()


def run_on_small_disk(mount: Path, steps: list[dict]) -> tuple[str, list[dict]]:
    """Run commands on a small file system mounted at `mount` (an empty folder).

    Each step: ``{"cmd": [...], "size": "150k", "fsize": bytes, "copy_to": path}``; the tmpfs is
    (re)sized to `size` before the step (or, without tmpfs, every file is limited to `fsize`
    bytes), and after it the files under `mount` are listed (and copied to `copy_to`).

    Returns
    -------
    (mechanism, results): "tmpfs (ENOSPC)" or "RLIMIT_FSIZE (EFBIG)", and per step
    ``{"rc", "stderr", "files": {relative path: bytes}}``.
    """
    mode = "tmpfs" if tmpfs_available() else "fsize"
    spec = json.dumps({"mount": str(mount), "mode": mode, "steps": [
        {k: (str(v) if k == "copy_to" else v) for k, v in s.items()} for s in steps]})
    cmd = [sys.executable, "-c", _IN_NAMESPACE, spec]
    if mode == "tmpfs":
        cmd = ["unshare", "-rm", *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env(), cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return ("tmpfs (ENOSPC)" if mode == "tmpfs" else "RLIMIT_FSIZE (EFBIG)"), json.loads(p.stdout)


def unprivileged_prefix() -> list[str] | None:
    """A command prefix that runs as a user to whom permissions apply (None: not possible here)."""
    if os.geteuid() != 0:
        return []
    if shutil.which("unshare") is None:
        return None
    p = subprocess.run(["unshare", "-U", "--map-user=1000", "--map-group=1000", "true"], capture_output=True)
    return ["unshare", "-U", "--map-user=1000", "--map-group=1000"] if p.returncode == 0 else None


def run_with_memory_limit(limit_bytes: int, *args, timeout: float = 120) -> subprocess.CompletedProcess:
    """`pipeline ARGS` in a subprocess whose address space is limited to `limit_bytes`."""
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return subprocess.run(pipeline_cmd(*args), capture_output=True, text=True, env=env(), cwd=ROOT,
                          preexec_fn=limit, timeout=timeout)
