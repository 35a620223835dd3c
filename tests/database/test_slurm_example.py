"""The SLURM example of database/README.md builds a valid dask-jobqueue cluster: its SLURMCluster(...) call,
read from the README itself, makes a job script of one single-threaded worker process per core (no job is
submitted: the script is only written)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "database" / "README.md"


def test_the_readme_s_slurm_cluster_gives_one_single_threaded_worker_per_core():
    dask_jobqueue = pytest.importorskip("dask_jobqueue")
    text = README.read_text(encoding="utf-8")
    call = re.search(r"cluster = (SLURMCluster\(.*?\))\n", text, flags=re.S)
    assert call, "the SLURM example is missing from database/README.md"
    cluster = eval(call.group(1), {"SLURMCluster": dask_jobqueue.SLURMCluster})  # the documented arguments
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    assert "#SBATCH --partition=compute" in script and "#SBATCH -t 24:00:00" in script
    assert "--nworkers 16" in script and "--nthreads 1" in script     # 16 processes of one thread: one run a core
