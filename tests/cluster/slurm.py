"""A one-node SLURM cluster for tests: munged, slurmctld and slurmd on this machine, all in one temporary folder.

`OneNodeSlurm` writes a `slurm.conf` for this machine's cores (as `slurmd -C` reports them) with its own ports,
state, spool, log and pid files and its own munge socket and key, so nothing system-wide is read or changed. Every
`srun` of the cluster runs an SrunProlog/SrunEpilog that appends the step's id, its start or end time and the
srun command line to a step log: without slurmdbd there is no `sacct`, and this log, cross-checked against the
steps slurmd reports launching, is the record of which recipe ran as which job step.

Leaving the context stops whatever it started, whatever happened inside: jobs are cancelled, the daemons shut
down, every process that carries this cluster's SLURM_CONF in its environment (daemons, job steps and the
programs they ran) is ended by its pid, and the folder is removed. `leftovers` lists what could not be ended.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

COMMANDS = ("munged", "munge", "slurmctld", "slurmd", "sbatch", "srun", "sinfo", "squeue", "scontrol", "scancel")

_PROLOG = """#!/bin/sh
# srun runs this before (start) and after (end) every job step; its parent is that srun.
printf '%s\\t%s\\t%s.%s\\t%s\\n' {kind} "$(date +%s.%N)" "$SLURM_JOB_ID" "$SLURM_STEP_ID" \\
  "$(tr '\\0' '\\t' < /proc/$PPID/cmdline)" >> {log}
"""


def unavailable_reason() -> str | None:
    """Why a one-node SLURM cannot be started here, or None when it can."""
    if not Path("/proc/self/environ").exists():
        return "needs Linux (/proc)"
    if os.geteuid() != 0:
        return "slurmd launches job steps as their user and must run as root; run the cluster test as root"
    missing = [c for c in COMMANDS if shutil.which(c) is None]
    if missing:
        return (f"SLURM is not installed ({', '.join(missing)} not found); `apt-get install slurm-wlm munge` "
                f"provides it (`make test-cluster` does this when run as root)")
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Step:
    """One job step from the step log: `job.step`, start and end times (epoch s), the srun command line."""

    id: str
    argv: list[str]
    start: float
    end: float | None = None


def parse_step_log(text: str) -> list[Step]:
    """Steps in start order from the prolog/epilog lines (`start|end <tab> time <tab> job.step <tab> argv...`)."""
    steps: dict[str, Step] = {}
    for line in text.splitlines():
        parts = line.rstrip("\t").split("\t")
        if len(parts) < 3 or parts[0] not in ("start", "end"):
            raise ValueError(f"step log: unreadable line {line!r}")
        kind, when, sid, argv = parts[0], float(parts[1]), parts[2], parts[3:]
        if kind == "start":
            if sid in steps:
                raise ValueError(f"step log: step {sid} started twice")
            steps[sid] = Step(sid, argv, when)
        else:
            if sid not in steps:
                raise ValueError(f"step log: step {sid} ended but never started")
            steps[sid].end = when
    return sorted(steps.values(), key=lambda s: s.start)


def max_concurrent(steps: list[Step]) -> int:
    """The largest number of steps running at one time (a step without an end counts as still running)."""
    events = sorted([(s.start, 1) for s in steps] + [(s.end, -1) for s in steps if s.end is not None],
                    key=lambda e: (e[0], e[1]))
    best = now = 0
    for _, d in events:
        now += d
        best = max(best, now)
    return best


def launched_step_ids(slurmd_log: str) -> list[str]:
    """The step ids slurmd says it launched (`launch task StepId=J.S request ...`)."""
    return re.findall(r"launch task StepId=(\d+\.\d+) request", slurmd_log)


@dataclass
class OneNodeSlurm:
    """A private one-node SLURM cluster (use as a context manager)."""

    start_timeout_s: float = 120.0
    root: Path = field(init=False)
    conf: Path = field(init=False)
    step_log: Path = field(init=False)
    node: str = field(init=False)
    cpus: int = field(init=False)
    version: str = field(init=False, default="")
    leftovers: list[int] = field(init=False, default_factory=list)
    _procs: list[subprocess.Popen] = field(init=False, default_factory=list)

    # -- start -------------------------------------------------------------------------------------------------
    def __enter__(self) -> OneNodeSlurm:
        # A short path under /tmp: a Unix socket's path is limited to 107 bytes.
        self.root = Path(tempfile.mkdtemp(prefix="beakslurm-", dir="/tmp"))
        try:
            self._start()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    @property
    def env(self) -> dict[str, str]:
        """The environment for this cluster's client commands (sbatch, sinfo, ...), as from a login shell."""
        env = dict(os.environ)
        env["SLURM_CONF"] = str(self.conf)
        # Neither an enclosing job's SLURM settings nor an enclosing make's jobserver reach this cluster's jobs.
        for k in [k for k in env if k.startswith(("SLURM_", "SBATCH_", "SRUN_", "SALLOC_")) and k != "SLURM_CONF"
                  or k in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEFILES")]:
            del env[k]
        return env

    def _start(self) -> None:
        r = self.root
        r.chmod(0o755)  # munged wants every folder above its socket searchable by all
        for sub in ("munge", "state", "spool", "log"):
            (r / sub).mkdir()
        (r / "munge").chmod(0o755)
        key = r / "munge" / "munge.key"
        key.write_bytes(os.urandom(1024))
        key.chmod(0o400)
        sock = r / "munge" / "munge.socket"
        self.conf = r / "slurm.conf"
        self.step_log = r / "steps.log"
        self.step_log.touch()
        self.version = subprocess.run(["slurmctld", "-V"], capture_output=True, text=True).stdout.strip()

        self._spawn("munged", ["munged", "-F", f"--key-file={key}", f"--socket={sock}",
                               f"--pid-file={r / 'munge' / 'munged.pid'}", f"--log-file={r / 'log' / 'munged.log'}",
                               f"--seed-file={r / 'munge' / 'munged.seed'}"])
        self._wait(lambda: sock.exists() and subprocess.run(
            ["munge", "-n", "-S", str(sock)], capture_output=True).returncode == 0, "munged to answer")

        hw = subprocess.run(["slurmd", "-C"], capture_output=True, text=True, check=True).stdout.splitlines()[0]
        fields = dict(kv.split("=", 1) for kv in hw.split())
        self.node = fields["NodeName"]
        self.cpus = int(fields["CPUs"])
        node_line = " ".join(f"{k}={fields[k]}" for k in ("NodeName", "CPUs", "Boards", "SocketsPerBoard",
                                                          "CoresPerSocket", "ThreadsPerCore", "RealMemory")
                             if k in fields)
        for kind in ("start", "end"):
            hook = r / f"srun-{kind}.sh"
            hook.write_text(_PROLOG.format(kind=kind, log=self.step_log))
            hook.chmod(0o755)
        host = socket.gethostname().split(".")[0]
        self.conf.write_text("\n".join([
            "ClusterName=beaktest",
            f"SlurmctldHost={host}(127.0.0.1)",
            f"SlurmctldPort={_free_port()}",
            f"SlurmdPort={_free_port()}",
            "AuthType=auth/munge",
            "CredType=cred/munge",
            f"AuthInfo=socket={sock}",
            "SlurmUser=root",
            "SlurmdUser=root",
            f"StateSaveLocation={r / 'state'}",
            f"SlurmdSpoolDir={r / 'spool'}",
            f"SlurmctldPidFile={r / 'slurmctld.pid'}",
            f"SlurmdPidFile={r / 'slurmd.pid'}",
            f"SlurmctldLogFile={r / 'log' / 'slurmctld.log'}",
            f"SlurmdLogFile={r / 'log' / 'slurmd.log'}",
            "MailProg=/bin/true",
            "ProctrackType=proctrack/linuxproc",
            "TaskPlugin=task/none",
            "JobAcctGatherType=jobacct_gather/none",
            "AccountingStorageType=accounting_storage/none",
            "JobCompType=jobcomp/none",
            "SelectType=select/cons_tres",
            "SelectTypeParameters=CR_CPU",
            "MpiDefault=none",
            "SwitchType=switch/none",
            "ReturnToService=2",
            f"SrunProlog={r / 'srun-start.sh'}",
            f"SrunEpilog={r / 'srun-end.sh'}",
            f"{node_line} NodeAddr=127.0.0.1 State=UNKNOWN",
            f"PartitionName=beak Nodes={self.node} Default=YES MaxTime=INFINITE State=UP",
            "",
        ]))
        self._spawn("slurmctld", ["slurmctld", "-D", "-f", str(self.conf)])
        self._spawn("slurmd", ["slurmd", "-D", "-f", str(self.conf)])
        self._wait(lambda: self.client(["sinfo", "-h", "-N", "-o", "%T"]).stdout.strip() == "idle",
                   f"node {self.node} to be idle in sinfo")

    def _spawn(self, name: str, argv: list[str]) -> None:
        out = open(self.root / "log" / f"{name}.out", "w")  # noqa: SIM115 - kept open for the daemon's life
        self._procs.append(subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=self.env,
                                            start_new_session=True))
        out.close()

    def _wait(self, ready, what: str) -> None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < self.start_timeout_s:
            dead = [p for p in self._procs if p.poll() is not None]
            if dead:
                raise RuntimeError(f"waiting for {what}: {dead[0].args[0]} exited ({dead[0].returncode}); "
                                   f"logs:\n{self.logs()}")
            with contextlib.suppress(subprocess.SubprocessError, OSError):
                if ready():
                    return
            time.sleep(0.5)
        raise RuntimeError(f"{what}: not after {self.start_timeout_s:.0f} s; logs:\n{self.logs()}")

    # -- use ---------------------------------------------------------------------------------------------------
    def client(self, argv: list[str], timeout: float = 30, **kw) -> subprocess.CompletedProcess:
        return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=kw.pop("env", self.env),
                              **kw)

    def sbatch_wait(self, script: Path, options: list[str], cwd: Path, export: dict[str, str], timeout: float,
                    unset: tuple[str, ...] = ()) -> tuple[int, str, str]:
        """Submit `script` with `options` from `cwd` with `export` set and `unset` removed from the environment,
        and wait for it: (exit status, job id, job output)."""
        out = self.root / "job-%j.out"
        env = {k: v for k, v in (self.env | export).items() if k not in unset}
        proc = self.client(["sbatch", "--wait", "--parsable", f"--output={out}", *options, str(script)],
                           timeout=timeout, cwd=cwd, env=env)
        job = proc.stdout.strip().split(";")[0]
        path = Path(str(out).replace("%j", job))
        text = path.read_text() if job and path.exists() else ""
        return proc.returncode, job, text + proc.stderr

    def steps(self) -> list[Step]:
        return parse_step_log(self.step_log.read_text())

    def launched(self) -> list[str]:
        return launched_step_ids((self.root / "log" / "slurmd.log").read_text())

    def logs(self) -> str:
        parts = []
        for p in sorted((self.root / "log").glob("*")):
            with contextlib.suppress(OSError):
                parts.append(f"--- {p.name}\n" + p.read_text()[-3000:])
        return "\n".join(parts)

    # -- stop --------------------------------------------------------------------------------------------------
    def _ours(self) -> list[int]:
        """Pids of the processes that carry this cluster's SLURM_CONF (daemons, steps, what the steps ran)."""
        mark = f"SLURM_CONF={self.conf}".encode()
        pids = []
        for d in Path("/proc").iterdir():
            if not d.name.isdigit() or int(d.name) == os.getpid():
                continue
            with contextlib.suppress(OSError):
                if mark in (d / "environ").read_bytes().split(b"\0"):
                    pids.append(int(d.name))
        return pids

    def __exit__(self, *exc) -> None:
        if not hasattr(self, "conf"):
            shutil.rmtree(self.root, ignore_errors=True)
            return
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            jobs = self.client(["squeue", "-h", "-o", "%i"], timeout=10).stdout.split()
            if jobs:
                self.client(["scancel", *jobs], timeout=10)
                t0 = time.monotonic()
                while self.client(["squeue", "-h", "-o", "%i"], timeout=10).stdout.split() and \
                        time.monotonic() - t0 < 30:
                    time.sleep(0.5)
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            self.client(["scontrol", "shutdown"], timeout=15)
        for p in reversed(self._procs):  # slurmd, slurmctld, then munged
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        for sig in (signal.SIGTERM, signal.SIGKILL):
            for pid in self._ours():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
            t0 = time.monotonic()
            while self._ours() and time.monotonic() - t0 < 10:
                time.sleep(0.2)
        self.leftovers = self._ours()
        shutil.rmtree(self.root, ignore_errors=True)
