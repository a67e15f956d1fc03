"""Where ``animrecon batch`` runs its tasks: a Dask ``LocalCluster`` sized to the machine, a
running scheduler, or workers started as SLURM / PBS / SGE jobs by dask-jobqueue. animrecon
starts no scheduler of its own: these are Dask's (docs/batch.md)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from animrecon.errors import AnimreconError


@dataclass
class Settings:
    """How and where a batch runs."""

    workers: int = 0  # 0: cores // threads
    threads: int = 1
    scheduler: str = ""
    cluster: str = ""  # slurm, pbs, sge
    cores: int = 1
    memory: str = "4GB"
    walltime: str = "01:00:00"
    queue: str = ""
    retries: int = 0
    chunk_frames: int = 0  # split fit / triangulate-bpst into parts of this many frames (0: no)
    chunk_overlap: int = 10  # frames each part reaches into its neighbours
    dry_run: bool = False
    options: list[str] = field(default_factory=list)  # global options passed on to each stage (--force, --set ...)


def client_for(s: Settings):
    """(a Dask Client, a function that closes what was started) for the settings."""
    from distributed import Client, LocalCluster

    if s.scheduler:
        try:
            client = Client(s.scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise AnimreconError(f"--scheduler {s.scheduler}: cannot connect ({exc})") from None
        return client, client.close
    if s.cluster:
        cluster = jobqueue_cluster(s)
        cluster.scale(jobs=max(1, s.workers or 1))
    else:
        cores = os.cpu_count() or 1
        workers = s.workers or max(1, cores // s.threads)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=40)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()

    return client, close


def jobqueue_cluster(s: Settings):
    """The dask-jobqueue cluster of ``--cluster`` (not yet scaled: no job submitted)."""
    try:
        import dask_jobqueue
    except ImportError:
        raise AnimreconError("--cluster needs dask-jobqueue: pip install dask-jobqueue") from None
    kinds = {"slurm": "SLURMCluster", "pbs": "PBSCluster", "sge": "SGECluster"}
    if s.cluster not in kinds:
        raise AnimreconError(f"--cluster {s.cluster}: expected one of {', '.join(kinds)}")
    if s.cores < s.threads:
        raise AnimreconError(f"--cores {s.cores}: a job needs at least --threads ({s.threads}) cores")
    extra = {"queue": s.queue} if s.queue else {}
    if s.cluster == "slurm":  # book every core; the worker runs cores // threads tasks at once
        extra["job_cpu"] = s.cores
    elif s.cluster == "pbs":
        extra["resource_spec"] = f"select=1:ncpus={s.cores}:mem={s.memory}"
    env = [f"export OMP_NUM_THREADS={s.threads}"]
    return getattr(dask_jobqueue, kinds[s.cluster])(cores=s.cores // s.threads, processes=1, memory=s.memory,
                                                    walltime=s.walltime, job_script_prologue=env, **extra)
