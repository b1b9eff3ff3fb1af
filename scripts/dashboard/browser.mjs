// One pass of the dashboard in chromium: upload a capture, start a preview job, watch its progress reach
// 100% without ever going back, check the viewer shows moving garments, download result.glb. With a key,
// the page first shows the 401, then works with the key, the job asks for the body in result.glb, and a
// second job is cancelled and deleted from its page.
// Usage: node scripts/dashboard/browser.mjs BASE_URL CAPTURE.zip SCREENSHOT.png [API_KEY]
import { readFile } from 'node:fs/promises';
import { chromium } from 'playwright-core';

const [base, archive, screenshot, key] = process.argv.slice(2);
const label = key ? 'with API keys' : 'without API keys';
const fail = (msg) => { throw new Error(`dashboard ${label}: ${msg}`); };

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  // No GPU here: WebGL through ANGLE's software rasterizer.
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'],
});
try {
  const context = await browser.newContext({ acceptDownloads: true, viewport: { width: 1200, height: 1500 } });
  const page = await context.newPage();
  const problems = [];
  const elsewhere = [];
  page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
  page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
  page.on('request', (r) => {
    const u = r.url();
    if (!u.startsWith(base) && !u.startsWith('blob:') && !u.startsWith('data:')) elsewhere.push(u);
  });
  const api = [];
  page.on('request', (r) => {
    const path = new URL(r.url()).pathname;
    if (r.url().startsWith(base)) api.push(`${r.method()} ${path}`);
  });

  const resp = await page.goto(`${base}/`);
  const csp = resp.headers()['content-security-policy'] || '';
  if (!csp.includes("default-src 'self'")) fail(`the page's CSP is ${JSON.stringify(csp)}`);

  if (key) {
    // Without the key the list is refused, and the page says why.
    await page.waitForSelector('#banner:not([hidden])', { timeout: 10000 });
    const text = await page.textContent('#banner');
    if (!/API key/.test(text)) fail(`the banner says ${JSON.stringify(text)}`);
    problems.length = 0; // the 401 the browser logged was the point
    await page.fill('#api-key', key);
    await page.click('#key-form button[type=submit]');
    await page.waitForSelector('#banner[hidden]', { state: 'attached', timeout: 10000 });
  }

  await page.setInputFiles('#file', archive);
  await page.waitForSelector('#capture:not([hidden])', { timeout: 30000 });
  const summary = await page.textContent('#capture-summary');
  if (!/8 at 30 fps/.test(summary)) fail(`the capture summary reads ${JSON.stringify(summary)}`);
  const garments = await page.$$eval('#garments input', (xs) => xs.map((x) => x.value));
  if (!garments.includes('long_sleeve_upper') || !garments.includes('long_pants')) {
    fail(`the suggested garments are ${garments}`);
  }
  await page.screenshot({ path: screenshot.replace(/\.png$/, '-upload.png') });
  await page.selectOption('#preset', 'preview');
  await page.fill('#threads', '1');
  // The keyed pass also asks for the body in result.glb.
  if (key) await page.check('#include-body');
  await page.click('#start');
  await page.waitForURL(/#\/jobs\//, { timeout: 10000 });
  await page.waitForFunction(() => window.recmvDashboard.job?.status === 'succeeded'
    || ['failed', 'cancelled'].includes(window.recmvDashboard.job?.status), null, { timeout: 240000 });
  const job = await page.evaluate(() => window.recmvDashboard.job);
  if (job.status !== 'succeeded') fail(`the job ${job.status}: ${JSON.stringify(job.error)}`);
  await page.waitForSelector('#viewer[data-ready=true]', { timeout: 60000 });

  const history = await page.evaluate(() => window.recmvDashboard.progressHistory);
  if (history.some((p, i) => i > 0 && p < history[i - 1])) fail(`the bar went back: ${history}`);
  if (history[history.length - 1] !== 1) fail(`the bar ended at ${history[history.length - 1]}`);
  if (history.length < 4) fail(`the bar showed only ${history}`);
  const percent = await page.textContent('#job-percent');
  if (percent !== '100%') fail(`the bar reads ${percent}`);
  const stages = await page.$$eval('#stages li', (xs) => xs.map((x) => x.textContent));
  if (!stages.some((s) => s.startsWith('pose')) || stages.some((s) => s.endsWith('running'))) {
    fail(`the stage timeline is ${stages}`);
  }
  const lines = await page.$$eval('#iou-plot polyline', (xs) => xs.length);
  if (lines !== 2) fail(`the IoU plot has ${lines} lines`);
  const reportUrl = new URL(job.artifacts.find((a) => a.name === 'report.json').url, base).href;
  const auth = key ? { Authorization: `Bearer ${key}` } : {};
  const report = await (await context.request.get(reportUrl, { headers: auth })).json();
  const points = report.garments.reduce((n, g) => n + g.mask_iou.length, 0);
  const dots = await page.$$eval('#iou-plot circle', (xs) => xs.length);
  if (dots !== points) fail(`the IoU plot shows ${dots} points of the report's ${points}`);

  // The viewer: garments cover part of the canvas, and two frames of the animation differ.
  const frames = await page.evaluate(() => window.recmvDashboard.viewer.frames);
  if (frames !== 8) fail(`the viewer has ${frames} frames`);
  const parts = await page.evaluate(() => window.recmvDashboard.viewer.garments.map((g) => g.name));
  const want = ['long_sleeve_upper', 'long_pants', ...(key ? ['body'] : [])];
  if (parts.length !== want.length || !want.every((w) => parts.includes(w))) fail(`the viewer shows ${parts}`);
  await page.click('#play'); // pause
  await page.fill('#frame', '0');
  await page.dispatchEvent('#frame', 'input');
  const first = await page.evaluate(() => window.recmvDashboard.viewer.inspect());
  await page.locator('#viewer').screenshot({ path: screenshot });
  // Half the video on: the synthetic rotation's first and last frames are the same pose.
  await page.fill('#frame', String(Math.floor(frames / 2)));
  await page.dispatchEvent('#frame', 'input');
  const last = await page.evaluate(() => window.recmvDashboard.viewer.inspect());
  const differ = (a, b) => a.signature.filter((v, i) => Math.abs(v - b.signature[i]) > 8).length;
  const changed = differ(first, last);
  if (first.foreground < 0.03 || first.foreground > 0.9) {
    fail(`garments cover ${(100 * first.foreground).toFixed(1)}% of the canvas`);
  }
  if (changed < 20) fail(`frames 1 and ${frames / 2 + 1} differ in ${changed} of 18432 channels`);
  // Hiding a garment changes what the canvas shows (the background, or the body behind it).
  await page.uncheck('#show-0');
  const hidden = await page.evaluate(() => window.recmvDashboard.viewer.inspect());
  if (differ(hidden, last) < 20) fail('hiding a garment left the canvas as it was');
  await page.check('#show-0');

  // result.glb from the artifact list, through the dashboard's own download.
  const [download] = await Promise.all([
    page.waitForEvent('download', { timeout: 30000 }),
    page.click('#artifacts a[data-name="result.glb"]'),
  ]);
  const glb = await readFile(await download.path());
  const artifact = job.artifacts.find((a) => a.name === 'result.glb');
  if (glb.toString('latin1', 0, 4) !== 'glTF' || glb.length !== artifact.bytes) {
    fail(`the download is ${glb.length} bytes starting ${JSON.stringify(glb.toString('latin1', 0, 4))}`);
  }

  // The job list: the job, newest first, and the status filter.
  await page.click('header h1 a');
  const row = `#job-rows tr[data-job="${job.id}"]`;
  await page.waitForSelector(row, { timeout: 10000 });
  const status = await page.textContent(`${row} .status`);
  if (status !== 'succeeded') fail(`the job list says ${status}`);
  await page.selectOption('#status-filter', 'failed');
  await page.waitForSelector(row, { state: 'detached', timeout: 10000 });
  await page.selectOption('#status-filter', '');
  await page.click(`${row} a`);
  await page.waitForSelector('#viewer[data-ready=true]', { timeout: 60000 });

  // The whole job page too, for a person to look at.
  await page.screenshot({ path: screenshot.replace(/\.png$/, '-page.png'), fullPage: true });

  if (key) {
    // Cancel: a standard job, cancelled from its page while it runs or waits.
    await page.click('header h1 a');
    await page.setInputFiles('#file', archive);
    await page.waitForSelector('#capture:not([hidden])', { timeout: 30000 });
    await page.selectOption('#preset', 'standard');
    await page.click('#start');
    await page.waitForFunction((id) => window.recmvDashboard.job && window.recmvDashboard.job.id !== id
      && !location.hash.endsWith(id), job.id, { timeout: 10000 });
    const second = await page.evaluate(() => window.recmvDashboard.job.id);
    await page.click('#cancel');
    await page.waitForFunction(() => window.recmvDashboard.job?.status === 'cancelled', null, { timeout: 30000 });
    // Delete (after the page's confirmation): the job is gone from the API.
    page.once('dialog', (d) => d.accept());
    await page.click('#delete');
    await page.waitForURL((u) => !u.hash.includes(second), { timeout: 10000 });
    const gone = await context.request.get(`${base}/v1/jobs/${second}`, { headers: auth });
    if (gone.status() !== 404) fail(`the deleted job answers ${gone.status()}`);
  }

  const notApi = api.filter((r) => !/^(GET \/$|GET \/dashboard\/|(GET|POST|DELETE) \/v1\/)/.test(r));
  if (notApi.length) fail(`requests outside the documented API and static files: ${notApi}`);
  if (elsewhere.length) fail(`requests to other origins: ${elsewhere}`);
  if (problems.length) fail(problems.join('\n'));
  console.log(`dashboard ${label}: ok (progress ${history.length} steps, garments on ${(100 * first.foreground).toFixed(1)}% `
    + `of the canvas, ${changed} pixel channels differ between frames 1 and ${frames / 2 + 1}, result.glb ${glb.length} bytes)`);
} finally {
  await browser.close();
}
