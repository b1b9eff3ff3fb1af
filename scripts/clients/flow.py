"""The whole API flow through the Python client openapi-python-client generated from openapi/openapi.yaml.
Usage: flow.py BASE_URL CAPTURE_ZIP (the generated package `recmv_client` on PYTHONPATH; run.sh sets it up)."""

import json
import sys
import time

import httpx
from recmv_client import Client
from recmv_client.api.captures import create_capture
from recmv_client.api.jobs import cancel_job, create_job, delete_job, get_job, job_artifact, job_result
from recmv_client.models import Capture, CreateJob, Job, JobStatus, Preset
from recmv_client.types import File

TERMINAL = {JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED}
DEADLINE_S = 600
# Progress drops found while polling; checked after the rest of the flow so one run shows every failure.
DROPS = []


def short(value):
    """A value for a failure message: an unexpected answer may be megabytes of bytes."""
    text = repr(value)
    return text if len(text) <= 200 else text[:200] + "..."


def check(cond, what):
    if not cond:
        raise SystemExit(f"python client flow: {what}")


def a_job(client, capture_id):
    body = CreateJob(capture_id=capture_id, preset=Preset.PREVIEW, threads=1)
    job = create_job.sync(client=client, body=body)
    check(isinstance(job, Job), f"create job answered {short(job)}")
    return job


def poll_to_end(client, job_id):
    """Polls the job until it ends; every progress value is at least the one before."""
    seen = []
    start = time.monotonic()
    while True:
        job = get_job.sync(job_id, client=client)
        check(isinstance(job, Job), f"get job answered {short(job)}")
        seen.append(round(job.progress, 4))
        if job.status in TERMINAL:
            break
        check(time.monotonic() - start < DEADLINE_S, f"job {job_id} still {job.status} after {DEADLINE_S} s")
        time.sleep(0.2)
    drops = [(a, b) for a, b in zip(seen, seen[1:]) if b < a]
    if drops:
        DROPS.append(f"job {job_id}: progress went down {drops} in the polled sequence {seen}")
    return job, seen


def download(client, job):
    glb = job_result.sync(job.id, client=client)
    check(isinstance(glb, File), f"result.glb answered {short(glb)}")
    head = glb.payload.read(4)
    check(head == b"glTF", f"result.glb starts with {short(head)}, not b'glTF'")
    names = [a.name for a in job.artifacts]
    check("report.json" in names, f"no report.json among the artifacts {names}")
    report = job_artifact.sync(job.id, "report.json", client=client)
    check(isinstance(report, File), f"report.json answered {short(report)}")
    doc = json.loads(report.payload.read())
    check(isinstance(doc, dict) and doc, "report.json is not a JSON object")
    # A name with a slash: the client escapes it into one path segment, the server decodes it.
    obj = next((n for n in names if n.startswith("canonical/") and n.endswith(".obj")), None)
    check(obj, f"no canonical/*.obj among the artifacts {names}")
    mesh = job_artifact.sync(job.id, obj, client=client)
    check(isinstance(mesh, File), f"{obj} answered {short(mesh)}")
    lines = mesh.payload.read().decode().splitlines()
    has = lambda tag: any(x.startswith(tag) for x in lines)  # noqa: E731
    check(has("v ") and has("f "), f"{obj} has no vertex and face lines")


def cancel(client, capture_id):
    job = a_job(client, capture_id)
    answer = cancel_job.sync(job.id, client=client)
    check(isinstance(answer, Job), f"cancel answered {short(answer)}")
    end, _ = poll_to_end(client, job.id)
    check(end.status == JobStatus.CANCELLED, f"cancelled job ended {end.status}")
    return job.id


def delete(client, job_id):
    r = delete_job.sync_detailed(job_id, client=client)
    check(r.status_code == 204, f"delete answered {r.status_code}")
    r = get_job.sync_detailed(job_id, client=client)
    check(r.status_code == 404, f"a deleted job answers {r.status_code}")


def main():
    base, archive = sys.argv[1], sys.argv[2]
    client = Client(base_url=base, raise_on_unexpected_status=True, timeout=httpx.Timeout(60.0))
    with open(archive, "rb") as f:
        capture = create_capture.sync(client=client, body=File(payload=f, file_name="capture.zip"))
    check(isinstance(capture, Capture), f"upload answered {short(capture)}")
    job = a_job(client, capture.id)
    end, seen = poll_to_end(client, job.id)
    check(end.status == JobStatus.SUCCEEDED, f"job ended {end.status}: {end.error!r}")
    check(seen[-1] == 1.0, f"a succeeded job's progress is {seen[-1]}")
    download(client, end)
    cancelled = cancel(client, capture.id)
    delete(client, cancelled)
    delete(client, job.id)
    check(not DROPS, "everything else passed, but " + "; ".join(DROPS))
    print(f"python client flow: ok ({len(seen)} polls, progress {seen[0]} -> {seen[-1]})")


if __name__ == "__main__":
    main()
