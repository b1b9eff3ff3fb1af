// The whole API flow through openapi-fetch, typed by the openapi-typescript types of openapi/openapi.yaml.
// run.sh copies this file beside the generated schema.ts, compiles both with tsc and runs the result:
// node flow.js BASE_URL CAPTURE_ZIP
import fs from "node:fs";
import createClient from "openapi-fetch";
import type { components, paths } from "./schema.js";

type Job = components["schemas"]["Job"];
type Client = ReturnType<typeof createClient<paths>>;

const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);
const DEADLINE_MS = 600_000;
// Progress drops found while polling; checked after the rest of the flow so one run shows every failure.
const drops: string[] = [];

function check(cond: unknown, what: string): asserts cond {
  if (!cond) {
    throw new Error(`typescript client flow: ${what}`);
  }
}

async function aJob(client: Client, captureId: string): Promise<Job> {
  const { data, response } = await client.POST("/v1/jobs", {
    body: { capture_id: captureId, preset: "preview", threads: 1 },
  });
  check(data, `create job answered ${response.status}`);
  return data;
}

/** Polls the job until it ends; every progress value is at least the one before. */
async function pollToEnd(client: Client, jobId: string): Promise<{ job: Job; seen: number[] }> {
  const seen: number[] = [];
  const start = Date.now();
  for (;;) {
    const { data, response } = await client.GET("/v1/jobs/{job_id}", { params: { path: { job_id: jobId } } });
    check(data, `get job answered ${response.status}`);
    seen.push(Math.round(data.progress * 1e4) / 1e4);
    if (TERMINAL.has(data.status)) {
      const down = seen.flatMap((b, i) => (i > 0 && b < seen[i - 1] ? [[seen[i - 1], b]] : []));
      if (down.length > 0) {
        const sequence = JSON.stringify(seen);
        drops.push(`job ${jobId}: progress went down ${JSON.stringify(down)} in the polled sequence ${sequence}`);
      }
      return { job: data, seen };
    }
    check(Date.now() - start < DEADLINE_MS, `job ${jobId} still ${data.status} after ${DEADLINE_MS} ms`);
    await new Promise((r) => setTimeout(r, 200));
  }
}

async function download(client: Client, job: Job): Promise<void> {
  const path = { job_id: job.id };
  const glb = await client.GET("/v1/jobs/{job_id}/result.glb", { params: { path }, parseAs: "arrayBuffer" });
  check(glb.data, `result.glb answered ${glb.response.status}`);
  const magic = new TextDecoder().decode(new Uint8Array(glb.data, 0, 4));
  check(magic === "glTF", `result.glb starts with ${JSON.stringify(magic)}, not "glTF"`);
  check(glb.response.headers.get("content-type") === "model/gltf-binary", "result.glb's media type");
  const names = job.artifacts.map((a) => a.name);
  check(names.includes("report.json"), `no report.json among the artifacts ${names}`);
  const report = await client.GET("/v1/jobs/{job_id}/artifacts/{name}", {
    params: { path: { ...path, name: "report.json" } },
    parseAs: "text",
  });
  check(report.data !== undefined, `report.json answered ${report.response.status}`);
  const doc: unknown = JSON.parse(report.data);
  check(typeof doc === "object" && doc !== null && Object.keys(doc).length > 0, "report.json is not a JSON object");
  // A name with a slash: openapi-fetch escapes it into one path segment, the server decodes it.
  const obj = names.find((n) => n.startsWith("canonical/") && n.endsWith(".obj"));
  check(obj, `no canonical/*.obj among the artifacts ${names}`);
  const mesh = await client.GET("/v1/jobs/{job_id}/artifacts/{name}", {
    params: { path: { ...path, name: obj } },
    parseAs: "text",
  });
  check(mesh.data !== undefined, `${obj} answered ${mesh.response.status}`);
  const lines = mesh.data.split("\n");
  const has = (tag: string) => lines.some((l) => l.startsWith(tag));
  check(has("v ") && has("f "), `${obj} has no vertex and face lines`);
}

async function cancel(client: Client, captureId: string): Promise<string> {
  const job = await aJob(client, captureId);
  const { data, response } = await client.POST("/v1/jobs/{job_id}/cancel", { params: { path: { job_id: job.id } } });
  check(data, `cancel answered ${response.status}`);
  const { job: end } = await pollToEnd(client, job.id);
  check(end.status === "cancelled", `cancelled job ended ${end.status}`);
  return job.id;
}

async function remove(client: Client, jobId: string): Promise<void> {
  const params = { path: { job_id: jobId } };
  const gone = await client.DELETE("/v1/jobs/{job_id}", { params });
  check(gone.response.status === 204, `delete answered ${gone.response.status}`);
  const after = await client.GET("/v1/jobs/{job_id}", { params });
  check(after.response.status === 404, `a deleted job answers ${after.response.status}`);
}

async function main(): Promise<void> {
  const [base, archive] = process.argv.slice(2);
  check(base && archive, "usage: flow.js BASE_URL CAPTURE_ZIP");
  const client = createClient<paths>({ baseUrl: base });
  // openapi-fetch sends JSON unless told otherwise: the archive goes as it is, with its media type.
  const { data: capture, response } = await client.POST("/v1/captures", {
    body: new Blob([fs.readFileSync(archive)]),
    bodySerializer: (body) => body,
    headers: { "Content-Type": "application/zip" },
  });
  check(capture, `upload answered ${response.status}`);
  const job = await aJob(client, capture.id);
  const { job: end, seen } = await pollToEnd(client, job.id);
  check(end.status === "succeeded", `job ended ${end.status}: ${JSON.stringify(end.error)}`);
  check(seen[seen.length - 1] === 1, `a succeeded job's progress is ${seen[seen.length - 1]}`);
  await download(client, end);
  await remove(client, await cancel(client, capture.id));
  await remove(client, job.id);
  check(drops.length === 0, `everything else passed, but ${drops.join("; ")}`);
  console.log(`typescript client flow: ok (${seen.length} polls, progress ${seen[0]} -> ${seen[seen.length - 1]})`);
}

await main().catch((e: unknown) => {
  console.error(e instanceof Error ? e.message : e);
  process.exit(1);
});
