"""A real Dask cluster on the loopback interface for tests and benchmarks: a ``dask scheduler``
process and ``dask worker`` processes, each started in its own folder (its cwd and local
directory), as a user would start them on other machines. Nothing is shared with the client but
the scheduler address.

    with DaskCluster(tmp_path, workers=2) as c:
        run_study(study, out, scheduler=c.address)
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

DASK = str(Path(sys.executable).with_name("dask"))


class DaskCluster:
    """``dask scheduler`` + ``workers`` x ``dask worker`` (1 thread each, with a nanny that
    restarts a killed worker process), all on 127.0.0.1 with random ports.

    Args:
        root: folder under which ``scheduler/`` and ``worker-<k>/`` are created (their cwd).
        workers: worker count.
        preload: a Python file every worker imports at start-up (``dask worker --preload``).
        deadline: seconds after which every process of the cluster is killed (a hung test then
            fails instead of hanging).
    """

    def __init__(self, root: str | Path, workers: int = 2, *, preload: str | Path | None = None,
                 deadline: float = 600.0, start_timeout: float = 120.0) -> None:
        self.root = Path(root)
        self.n = workers
        self.preload = preload
        self.deadline = deadline
        self.start_timeout = start_timeout
        self.procs: list[subprocess.Popen] = []
        self.address = ""
        self._timer: threading.Timer | None = None

    # ------------------------------------------------------------------ processes
    def _env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
        # a study never waits forever on a cluster without workers
        env["DASK_DISTRIBUTED__SCHEDULER__NO_WORKERS_TIMEOUT"] = "60s"
        return env

    def _spawn(self, args: list[str], cwd: Path, log: str) -> subprocess.Popen:
        cwd.mkdir(parents=True, exist_ok=True)
        fh = open(cwd / log, "w")
        p = subprocess.Popen(args, cwd=cwd, stdout=fh, stderr=subprocess.STDOUT, env=self._env(),
                             start_new_session=True)
        fh.close()
        self.procs.append(p)
        return p

    def __enter__(self) -> "DaskCluster":
        self._timer = threading.Timer(self.deadline, self.kill)
        self._timer.daemon = True
        self._timer.start()
        try:
            sdir = self.root / "scheduler"
            sfile = sdir / "scheduler.json"
            self._spawn([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                         "--scheduler-file", str(sfile)], sdir, "scheduler.log")
            t0 = time.monotonic()
            while not sfile.exists() or not sfile.read_text().strip():
                if time.monotonic() - t0 > self.start_timeout or self.procs[0].poll() is not None:
                    raise RuntimeError(f"dask scheduler did not start: {(sdir / 'scheduler.log').read_text()[-2000:]}")
                time.sleep(0.1)
            time.sleep(0.1)  # the file may be written in two steps
            self.address = json.loads(sfile.read_text())["address"]
            for k in range(self.n):
                self.add_worker(k)
            if self.n:
                self.wait_for_workers(self.n)
        except BaseException:
            self.close()
            raise
        return self

    def add_worker(self, k: int | None = None, preload: str | Path | None = None) -> subprocess.Popen:
        """Start one more ``dask worker`` in its own folder ``worker-<k>/``."""
        k = len([p for p in self.procs[1:]]) if k is None else k
        wdir = self.root / f"worker-{k}"
        args = [DASK, "worker", self.address, "--nthreads", "1", "--nworkers", "1", "--host", "127.0.0.1",
                "--no-dashboard", "--local-directory", str(wdir / "local"), "--name", f"w{k}",
                "--death-timeout", "30"]
        pre = preload if preload is not None else self.preload
        if pre is not None:
            args += ["--preload", str(pre)]
        return self._spawn(args, wdir, "worker.log")

    def client(self):
        from distributed import Client

        return Client(self.address, timeout="30s")

    def wait_for_workers(self, n: int) -> None:
        with self.client() as c:
            c.wait_for_workers(n, timeout=self.start_timeout)

    def worker_pids(self) -> dict[str, int]:
        """Worker address -> pid of the worker process (the nanny's child)."""
        with self.client() as c:
            return c.run(os.getpid)

    # ------------------------------------------------------------------ shutdown
    def kill(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        for p in reversed(self.procs):  # workers first, then the scheduler
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in self.procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=15)

    def __exit__(self, *exc) -> None:
        self.close()

    def logs(self) -> str:
        return "\n".join(f"--- {p}\n{p.read_text()[-3000:]}" for p in sorted(self.root.glob("*/*.log")))
