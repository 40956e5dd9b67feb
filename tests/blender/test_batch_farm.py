"""batch on Dask workers (real local clusters, real Blender processes): a broken job fails
alone, a Blender process killed mid-job is replaced and its job run again (or reported), and
time and memory limits stop one job, not the batch."""

import hashlib
import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HEAD = REPO / "sample_blends" / "hm08_head.blend"
DERIVED = REPO / "sample_blends" / "hm08_derived_heads.blend"

# looked up, not imported: importing distributed here starts threads that hang bpy 4.5 at exit
if importlib.util.find_spec("distributed") is None:
    pytest.skip("batch --workers needs dask[distributed] (requirements/)", allow_module_level=True)


def shape_job(out, **extra):
    job = {
        "command": "shape",
        "input": str(HEAD),
        "object": "Head",
        "output": str(out),
        "sex": "male",
        "from_age": 25,
        "to_age": 70,
    }
    job.update(extra)
    return job


def age_job(out, name="caucasian_male_young"):
    return {
        "command": "age",
        "input": str(DERIVED),
        "object": name,
        "output": str(out),
        "years": 70,
        "sex": "male",
    }


def write_manifest(tmp_path, jobs):
    path = tmp_path / "JOBS.json"
    path.write_text(json.dumps({"jobs": jobs}))
    return path


def batch(tmp_path, manifest, *flags, wait=True):
    """Start ``batch`` in a subprocess (temporary files, worker logs included, in tmp_path)."""
    env = dict(os.environ, TMPDIR=str(tmp_path))
    report = tmp_path / "report.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "headaging_addon", "batch", str(manifest), "--report", str(report), *flags],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    if not wait:
        return proc, report
    out, err = proc.communicate(timeout=240)
    return proc.returncode, json.loads(report.read_text()), err


def test_a_broken_job_in_the_middle_fails_alone_and_the_others_are_written(tmp_path):
    outs = [tmp_path / "out" / f"h{i}.obj" for i in range(5)]
    jobs = [shape_job(o) for o in outs]
    jobs[2] = shape_job(outs[2], input=str(tmp_path / "missing.blend"))
    jobs[3] = shape_job(outs[3], no_such_flag=1)
    code, report, err = batch(tmp_path, write_manifest(tmp_path, jobs), "--workers", "2")

    assert code == 1 and report["ok"] is False
    assert report["failed"] == [2, 3] and report["succeeded"] == 3 and report["total"] == 5
    assert report["engine"] == "dask-local" and len(report["dask_workers"]) == 2
    entries = report["jobs"]
    assert [e["job"] for e in entries] == [0, 1, 2, 3, 4]
    assert "input file not found" in entries[2]["error"] and "unrecognized arguments" in entries[3]["error"]
    for i in (0, 1, 4):
        e = entries[i]
        assert e["ok"] and outs[i].is_file() and e["output"] == str(outs[i])
        assert e["worker"] in report["dask_workers"] and e["blender_pid"] != os.getpid()
        assert e["wall_seconds"] > 0 and 100 < e["peak_memory_mb"] < 4000
        assert e["input_hashes"] == {str(HEAD): hashlib.sha256(HEAD.read_bytes()).hexdigest()}
    assert not outs[2].exists() and not outs[3].exists()
    # nothing half-written is left: only the outputs and their completion records
    left = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert left == sorted([f"h{i}.obj" for i in (0, 1, 4)] + [f".h{i}.obj.headaging.json" for i in (0, 1, 4)])
    assert err.strip().splitlines() == ["headaging batch: error: 2 of 5 jobs failed (jobs [2, 3])"]
    assert sum(w["jobs"] for w in report["workers"].values()) == 5


def _parent_pid(pid):
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        return int(fh.read().rsplit(")", 1)[1].split()[1])


def _kill_when_aging(tmp_path, proc, whom, timeout=120):
    """SIGKILL, once the age job has read its input (the derived heads; the other jobs read the
    sample head), the Blender process running it (``whom="blender"``) or the Dask worker process
    that drives that one; returns the pid. The job writes its output only at its end, so this is
    mid-job."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        for log in tmp_path.glob("headaging_worker_*.log"):
            if re.search(r'Read blend: "[^"]*hm08_derived_heads\.blend', log.read_text(errors="replace")):
                pid = int(re.search(r"headaging_worker_(\d+)\.log", log.name).group(1))
                victim = pid if whom == "blender" else _parent_pid(pid)
                assert victim != proc.pid
                os.kill(victim, signal.SIGKILL)
                return victim
        time.sleep(0.05)
    raise AssertionError("the age job never started")


@pytest.mark.parametrize("whom,retries", [("blender", 1), ("blender", 0), ("dask-worker", 0)])
def test_a_worker_killed_mid_job_is_replaced_and_the_rest_finish(tmp_path, whom, retries):
    outs = [tmp_path / "out" / "aged.blend"] + [tmp_path / "out" / f"h{i}.obj" for i in range(1, 4)]
    jobs = [age_job(outs[0])] + [shape_job(o) for o in outs[1:]]
    proc, report_path = batch(
        tmp_path, write_manifest(tmp_path, jobs), "--workers", "2", "--retries", str(retries), wait=False
    )
    killed = _kill_when_aging(tmp_path, proc, whom)
    _, err = proc.communicate(timeout=240)
    report = json.loads(report_path.read_text())
    first = report["jobs"][0]
    assert all(e["ok"] for e in report["jobs"][1:]) and all(o.is_file() for o in outs[1:])
    if whom == "dask-worker":  # the scheduler gives the lost task to a worker again
        assert proc.returncode == 0, err
        assert first["ok"] and outs[0].is_file() and first["attempts"] == 1
    elif retries:  # a new Blender process on the same worker runs the job again
        assert proc.returncode == 0, err
        assert first["ok"] and first["attempts"] == 2 and outs[0].is_file()
        assert first["blender_pid"] != killed
    else:
        assert proc.returncode == 1 and report["failed"] == [0]
        assert first["attempts"] == 1 and first["failure"] == "crash"
        assert "killed" in first["error"] and "SIGKILL" in first["error"]
        assert not outs[0].exists() and not list((tmp_path / "out").glob(".aged.partial-*"))


def test_time_and_memory_limits_stop_one_job_and_not_the_batch(tmp_path):
    info = {"command": "info", "input": str(HEAD), "object": "Head"}
    jobs = [info, age_job(tmp_path / "out" / "slow.blend"), info]
    code, report, _ = batch(tmp_path, write_manifest(tmp_path, jobs), "--workers", "1", "--timeout", "1.5")
    assert code == 1 and report["failed"] == [1]
    slow = report["jobs"][1]
    assert slow["failure"] == "timeout" and "timed out after 1.5 s" in slow["error"]
    assert report["jobs"][0]["info"]["vertices"] == report["jobs"][2]["info"]["vertices"] == 4280
    assert not (tmp_path / "out" / "slow.blend").exists()

    # peaks measured without a limit (bpy 5.0 / 4.5): info 282 / 276 MiB, age 406 / 400 MiB (the
    # aligned cut's head is smaller than bisection's, which peaked above 420)
    jobs[1] = age_job(tmp_path / "out" / "big.blend")
    code, report, _ = batch(
        tmp_path, write_manifest(tmp_path, jobs), "--workers", "1", "--memory-limit", "340"
    )
    assert code == 1 and report["failed"] == [1], report["jobs"]
    big = report["jobs"][1]
    assert big["failure"] == "memory" and "over the limit of 340 MiB" in big["error"]
    assert all(report["jobs"][i]["peak_memory_mb"] < 340 for i in (0, 2))


def test_an_existing_cluster_started_with_dask_scheduler_and_dask_worker(tmp_path):
    """What README tells a farm to do: `dask scheduler` and `dask worker` from the add-on's
    venv, then `batch --scheduler ADDRESS`."""
    dask = Path(sys.executable).with_name("dask")
    if not dask.exists():
        pytest.skip(f"{dask} is absent (the dask command comes with dask[distributed])")
    env = dict(os.environ, TMPDIR=str(tmp_path), PYTHONPATH=str(REPO), DASK_LOGGING__DISTRIBUTED="error")
    info = tmp_path / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env, "cwd": tmp_path}
    started = [
        subprocess.Popen(
            [str(dask), "scheduler", "--scheduler-file", str(info), "--port", "0", "--no-dashboard"], **quiet
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        started.append(
            subprocess.Popen(
                [str(dask), "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                **quiet,
            )
        )
        outs = [tmp_path / "out" / f"h{i}.obj" for i in range(2)]
        manifest = write_manifest(tmp_path, [shape_job(o) for o in outs])
        code, report, err = batch(tmp_path, manifest, "--scheduler", address)
        assert code == 0, err
        assert report["engine"] == "dask" and report["scheduler"] == address
        assert len(report["dask_workers"]) == 1 and all(o.is_file() for o in outs)
        assert {e["worker"] for e in report["jobs"]} == set(report["dask_workers"])
    finally:
        for proc in reversed(started):
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
