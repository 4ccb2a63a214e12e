// The viewer check: opens walkassist's recordings and a live run in Foxglove Studio 1.48
// (the npm package @foxglove/studio-base, MPL-2.0, from which Lichtblick was forked),
// running in headless Chromium, imports the shipped layouts through the app's own
// "Import layout" button, and writes screenshots plus a JSON report of what the app
// showed (panel titles, error notices, page errors). See README.md beside this file.
//
//   node check.mjs --out DIR --layout L.json --live-layout LL.json \
//        --recording demo=runs/demo.mcap --recording slope=runs/slope.mcap \
//        --live-command ".venv/bin/walkassist run --scenario paper-slope-16 --realtime --live 127.0.0.1:{port}"
//
// Everything listens on 127.0.0.1 only. Exit status 1 if a check failed.
import { spawn } from "node:child_process";
import fs from "node:fs";
import http from "node:http";
import net from "node:net";
import { createRequire } from "node:module";
import path from "node:path";
import { parseArgs } from "node:util";

const HERE = path.dirname(new URL(import.meta.url).pathname);
const require = createRequire(path.join(process.cwd(), "package.json"));
const puppeteer = require("puppeteer-core");
const { WebSocket, WebSocketServer } = require("ws");

const { values: opts } = parseArgs({
  options: {
    out: { type: "string", default: "shots" },
    layout: { type: "string" },
    "live-layout": { type: "string" },
    recording: { type: "string", multiple: true, default: [] },
    "live-command": { type: "string" },
    "live-shots": { type: "string", default: "3,8" },
    times: { type: "string", default: "0,3,6,9.45" },
    chromium: { type: "string", default: "/usr/bin/chromium" },
    width: { type: "string", default: "1600" },
    height: { type: "string", default: "1000" },
  },
});
fs.mkdirSync(opts.out, { recursive: true });

// -- a static server with byte ranges (the app reads a remote MCAP by ranges) ----------

const TYPES = { ".js": "text/javascript", ".html": "text/html", ".wasm": "application/wasm",
  ".json": "application/json", ".png": "image/png", ".css": "text/css", ".ttf": "font/ttf",
  ".woff": "font/woff", ".woff2": "font/woff2", ".svg": "image/svg+xml" };
const ROOTS = [HERE, process.cwd()]; // the host page, then node_modules
const FILES = new Map(); // /files/NAME -> path

function resolve(pathname) {
  if (pathname.startsWith("/files/")) { return FILES.get(pathname.slice("/files/".length)); }
  const rel = decodeURIComponent(pathname === "/" ? "/index.html" : pathname);
  for (const root of ROOTS) {
    const file = path.join(root, path.normalize(rel));
    if (file.startsWith(root) && fs.existsSync(file) && fs.statSync(file).isFile()) { return file; }
  }
  return undefined;
}

const server = http.createServer((req, res) => {
  const file = resolve(new URL(req.url, "http://127.0.0.1").pathname);
  if (!file) { res.writeHead(404); res.end(); return; }
  const size = fs.statSync(file).size;
  const headers = { "Content-Type": TYPES[path.extname(file)] ?? "application/octet-stream",
    "Accept-Ranges": "bytes", "Cache-Control": "no-store" };
  const range = /^bytes=(\d+)-(\d*)$/.exec(req.headers.range ?? "");
  let start = 0, end = size - 1;
  if (range) {
    start = Number(range[1]);
    end = range[2] ? Math.min(Number(range[2]), size - 1) : size - 1;
    res.writeHead(206, { ...headers, "Content-Range": `bytes ${start}-${end}/${size}`,
      "Content-Length": end - start + 1 });
  } else {
    res.writeHead(200, { ...headers, "Content-Length": size });
  }
  if (req.method === "HEAD" || size === 0) { res.end(); return; }
  fs.createReadStream(file, { start, end }).pipe(res);
});
await new Promise((ok) => server.listen(0, "127.0.0.1", ok));
const base = `http://127.0.0.1:${server.address().port}`;

// -- the subprotocol relay -----------------------------------------------------------
// Studio 1.48 (2023) asks for the subprotocol "foxglove.websocket.v1"; foxglove-sdk's
// server (walkassist --live) accepts its successor "foxglove.sdk.v1" only, which
// Foxglove and Lichtblick releases since December 2025 ask for. The relay accepts the
// old name from the browser, connects to the server with the new one and passes every
// frame through unchanged, so what the app decodes is what the server sent.

function startRelay(upstreamUrl) {
  const relay = new WebSocketServer({ host: "127.0.0.1", port: 0,
    handleProtocols: (protocols) => (protocols.has("foxglove.websocket.v1") ? "foxglove.websocket.v1" : false) });
  relay.stats = { messages: 0, firstNs: undefined, lastNs: undefined };
  relay.on("connection", (client) => {
    const upstream = new WebSocket(upstreamUrl, ["foxglove.sdk.v1"]);
    const pending = [];
    upstream.on("open", () => { for (const [data, binary] of pending.splice(0)) { upstream.send(data, { binary }); } });
    upstream.on("message", (data, binary) => {
      if (binary && data[0] === 1 && data.length >= 13) { // Message Data: op, u32 subscription, u64 log time
        const ns = Number(data.readBigUInt64LE(5));
        relay.stats.messages += 1;
        relay.stats.firstNs = Math.min(relay.stats.firstNs ?? ns, ns);
        relay.stats.lastNs = Math.max(relay.stats.lastNs ?? ns, ns);
      }
      if (client.readyState === WebSocket.OPEN) { client.send(data, { binary }); }
    });
    client.on("message", (data, binary) => {
      if (upstream.readyState === WebSocket.OPEN) { upstream.send(data, { binary }); } else { pending.push([data, binary]); }
    });
    const closeBoth = () => { client.close(); upstream.close(); };
    upstream.on("close", closeBoth); upstream.on("error", closeBoth);
    client.on("close", closeBoth); client.on("error", closeBoth);
  });
  return new Promise((ok) => relay.on("listening", () => ok(relay)));
}

// -- the browser -----------------------------------------------------------------------

const browser = await puppeteer.launch({
  executablePath: opts.chromium,
  headless: true,
  // software WebGL for the 3D panel; the sandbox needs user namespaces we may not have
  args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-dev-shm-usage", "--no-first-run"],
});
const sleep = (ms) => new Promise((ok) => setTimeout(ok, ms));
// How long to wait for the app (navigation, a panel, a button): generous, since the check
// runs on shared 2-core machines, where a loaded one took more than puppeteer's default
// 30 s to load the page. A wait is not a speed check; VIEWER_CHECK_WAIT_MS overrides it.
const WAIT_MS = Number(process.env.VIEWER_CHECK_WAIT_MS || 180000);
const report = { viewer: "Foxglove Studio 1.48.0 (@foxglove/studio-base)", checks: [] };

async function openApp(query) {
  const page = await browser.newPage();
  page.setDefaultNavigationTimeout(WAIT_MS);
  page.setDefaultTimeout(WAIT_MS);
  await page.setViewport({ width: Number(opts.width), height: Number(opts.height) });
  const seen = { pageErrors: [], consoleErrors: [], notFound: [] };
  page.on("response", (response) => {
    if (response.status() === 404) { seen.notFound.push(new URL(response.url()).pathname); }
  });
  page.on("pageerror", (err) => seen.pageErrors.push(String(err).slice(0, 500)));
  page.on("console", (msg) => {
    if (msg.type() === "error") { seen.consoleErrors.push(msg.text().slice(0, 500)); }
  });
  await page.goto(`${base}/${query}`);
  await page.waitForFunction(() => window.walkassistRendered === true, { timeout: WAIT_MS });
  return { page, seen };
}

/** Clicks the first visible button titled `title` (the app's icon buttons). */
async function clickTitle(page, title) {
  const visible = (t) => [...document.querySelectorAll(`button[title="${t}"]`)]
    .find((el) => el.getClientRects().length > 0 && !el.disabled);
  try {
    await page.waitForFunction(visible, { timeout: WAIT_MS }, title);
  } catch (err) {
    const shot = path.join(opts.out, "failed.png");
    await page.screenshot({ path: shot });
    throw new Error(`no button "${title}" (screenshot ${shot})`, { cause: err });
  }
  await page.evaluate((t, find) => new Function("t", `return (${find})(t)`)(t).click(),
    title, visible.toString());
}

async function clickText(page, selector, text) {
  try {
    await page.waitForFunction((sel, txt) => [...document.querySelectorAll(sel)]
      .some((el) => el.innerText.trim().split("\n")[0] === txt), { timeout: WAIT_MS }, selector, text);
  } catch (err) {
    const shot = path.join(opts.out, "failed.png");
    await page.screenshot({ path: shot });
    throw new Error(`no ${selector} "${text}" (screenshot ${shot})`, { cause: err });
  }
  await page.evaluate((sel, txt) => [...document.querySelectorAll(sel)]
    .find((el) => el.innerText.trim().split("\n")[0] === txt).click(), selector, text);
}

/** The app's own import: Layouts sidebar -> "Import layout" (the file picker returns `file`). */
async function importLayout(page, file) {
  FILES.set(path.basename(file), file);
  await page.evaluate((url) => { window.walkassistLayoutUrl = url; }, `${base}/files/${path.basename(file)}`);
  await clickTitle(page, "Layouts");
  const button = await page.waitForSelector('button[aria-label="Import layout"]', { timeout: WAIT_MS });
  await button.click();
  const name = path.basename(file, ".json");
  await page.waitForFunction((n) => document.body.innerText.includes(n), { timeout: WAIT_MS }, name);
  await clickTitle(page, "Layouts"); // close the sidebar again: the panels get the width
}

/** What the app shows: panel titles, notices (snackbars, alerts), the Problems count. */
async function readApp(page) {
  return page.evaluate(() => {
    const texts = (sel) => [...document.querySelectorAll(sel)].map((el) => el.innerText.trim()).filter(Boolean);
    return {
      notices: texts("#notistack-snackbar, .notistack-SnackbarContainer, [role=alert]"),
      body: document.body.innerText,
    };
  });
}

/** The titles the panel toolbars should show; the Log panel's toolbar holds its filter
 * bar instead of a title (in Studio 1.48 and in Lichtblick), so it is left out. */
function expectedTitles(layoutFile) {
  const layout = JSON.parse(fs.readFileSync(layoutFile, "utf8"));
  return Object.entries(layout.configById).filter(([id]) => !id.startsWith("RosOut!"))
    .map(([, config]) => config.foxglovePanelTitle).filter(Boolean);
}

/** Closes the first-run hint of the 3D panel ("Open settings to configure topics..."). */
async function dismissHints(page) {
  await page.evaluate(() => {
    for (const el of document.querySelectorAll("[role=tooltip]")) {
      el.querySelector("button")?.click();
    }
  });
}

function judge(name, seen, app, titles, shots) {
  const missing = titles.filter((t) => !app.body.includes(t));
  const plotTitled = (app.body.match(/^Plot$/gm) ?? []).length;
  const check = {
    name, screenshots: shots, missingTitles: missing, untitledPlots: plotTitled,
    notices: app.notices, pageErrors: seen.pageErrors, consoleErrors: seen.consoleErrors,
    notFound: seen.notFound,
  };
  check.ok = missing.length === 0 && app.notices.length === 0 && seen.pageErrors.length === 0;
  report.checks.push(check);
  console.log(`${check.ok ? "ok  " : "FAIL"} ${name}: ${shots.join(", ")}` +
    (missing.length ? `; missing titles ${JSON.stringify(missing)}` : "") +
    (app.notices.length ? `; notices ${JSON.stringify(app.notices)}` : "") +
    (seen.pageErrors.length ? `; page errors ${JSON.stringify(seen.pageErrors)}` : ""));
}

// -- recordings: opened at the start, as a user does, then seeks on the time bar --------
// The 3D panel's "follow-position" takes the orientation of its camera from the followed
// frame at the panel's first frame, so the layout is imported at the start. The later
// times are reached by clicking the time bar while paused: Studio 1.48 clears the 3D
// scene on the first Play after a paused seek and does not backfill it (its
// ThreeDeeRender returns early when a seek lands on the current time and handles the
// seek at the next time change; later Studio versions, hence Lichtblick, handle it at
// once), so a scene written once would vanish on Play here and not in those viewers.

/** Seek by clicking the playback time bar at `t` [s] of a recording `duration` [s] long. */
async function seek(page, t, duration) {
  const box = await page.evaluate(() => {
    const bar = [...document.querySelectorAll("div")].filter((el) => {
      const r = el.getBoundingClientRect();
      return getComputedStyle(el).cursor === "pointer" && r.width > window.innerWidth * 0.5
        && r.top > window.innerHeight - 120 && r.height > 10;
    }).sort((a, b) => a.getBoundingClientRect().width - b.getBoundingClientRect().width)[0];
    const r = bar.getBoundingClientRect();
    return { left: r.left, width: r.width, y: r.top + r.height / 2 };
  });
  await page.mouse.click(box.left + box.width * Math.min(t / duration, 0.999), box.y);
  await page.mouse.move(5, 5); // no hover tooltip over the panels
  if (t >= duration) { // the bar's last pixel is short of the end: step onto it
    await sleep(1500);
    await clickTitle(page, "Seek forward");
  }
}

async function durationOf(page) {
  // the data source sidebar (open at the start) shows DURATION as h:mm:ss.sss
  let text = await page.evaluate(() => document.body.innerText);
  if (!/DURATION/i.test(text)) {
    await clickTitle(page, "Data source");
    text = await page.evaluate(() => document.body.innerText);
  }
  const m = /DURATION\s+(\d+):(\d+):(\d+(?:\.\d+)?)/i.exec(text);
  return m ? Number(m[1]) * 3600 + Number(m[2]) * 60 + Number(m[3]) : undefined;
}

for (const spec of opts.recording) {
  const [name, file] = spec.split("=");
  FILES.set(path.basename(file), file);
  const url = `${base}/files/${path.basename(file)}`;
  const { page, seen } = await openApp(`?ds=remote-file&ds.url=${encodeURIComponent(url)}`);
  await page.waitForFunction(() => document.body.innerText.includes("/walker/pose"), { timeout: WAIT_MS });
  const duration = await durationOf(page);
  if (!duration) { throw new Error(`${name}: the app shows no duration`); }
  await importLayout(page, opts.layout);
  await sleep(6000); // the plots load the whole file in blocks
  await dismissHints(page);
  await sleep(500);
  const shots = [];
  for (const t of opts.times.split(",").map(Number)) {
    if (t > 0) { await seek(page, t, duration); await sleep(3000); }
    const shot = path.join(opts.out, `${name}-t${t}.png`);
    await page.screenshot({ path: shot });
    shots.push(shot);
  }
  judge(name, seen, await readApp(page), expectedTitles(opts.layout), shots);
  await page.close();
}

// -- a live run: the layout first, then "New connection" -> Foxglove WebSocket ---------

async function listening(port) {
  // a bare TCP connection (no WebSocket handshake: the server does not count a client)
  return new Promise((ok) => {
    const socket = net.connect(port, "127.0.0.1");
    socket.on("connect", () => { socket.destroy(); ok(true); });
    socket.on("error", () => ok(false));
  });
}

if (opts["live-command"]) {
  const probe = http.createServer();
  await new Promise((ok) => probe.listen(0, "127.0.0.1", ok));
  const port = probe.address().port;
  await new Promise((ok) => probe.close(ok));
  const relay = await startRelay(`ws://127.0.0.1:${port}`);
  const { page, seen } = await openApp("");
  await importLayout(page, opts["live-layout"]);
  await dismissHints(page);
  // the connection dialog, filled in before the run starts
  await clickTitle(page, "Data source");
  await clickTitle(page, "New connection");
  await clickText(page, "[role=dialog] button, [role=dialog] [role=button]", "Open connection");
  await clickText(page, "button, [role=tab]", "Foxglove WebSocket");
  await sleep(1000);
  const field = "[role=dialog] input";
  await page.waitForSelector(field, { timeout: WAIT_MS });
  await page.click(field, { clickCount: 3 });
  await page.keyboard.press("Backspace");
  await page.type(field, `ws://127.0.0.1:${relay.address().port}`);
  // the run, and "Open" as soon as it listens
  const [cmd, ...args] = opts["live-command"].replaceAll("{port}", String(port)).split(" ");
  const run = spawn(cmd, args, { stdio: ["ignore", "pipe", "inherit"] });
  let runOut = "";
  run.stdout.on("data", (chunk) => { runOut += chunk; });
  const runDone = new Promise((ok) => run.on("exit", (code) => ok(code)));
  const started = Date.now();
  while (!(await listening(port)) && Date.now() - started < 60000) { await sleep(50); }
  await clickText(page, "[role=dialog] button", "Open");
  const t0 = Date.now();
  await clickTitle(page, "Data source"); // close the sidebar: the panels get the width
  const shots = [];
  for (const t of opts["live-shots"].split(",").map(Number)) {
    await sleep(Math.max(0, t * 1000 - (Date.now() - t0)));
    await dismissHints(page);
    await page.mouse.move(5, 5); // no hover highlight
    const shot = path.join(opts.out, `live-t${t}.png`);
    await page.screenshot({ path: shot });
    shots.push(shot);
  }
  const app = await readApp(page);
  const code = await runDone;
  judge("live run", seen, app, expectedTitles(opts["live-layout"]), shots);
  report.live = {
    command: opts["live-command"], exitCode: code, listenedAfterMs: t0 - started,
    summary: runOut.trim().split("\n").slice(-6), relayed: relay.stats,
  };
  console.log(`     live: ${relay.stats.messages} message frames relayed to the app, log times ` +
    `${relay.stats.firstNs / 1e9} .. ${relay.stats.lastNs / 1e9} s`);
  if (code !== 0) { report.checks.at(-1).ok = false; console.log(`FAIL live run: exit ${code}`); }
  relay.close();
  await page.close();
}

await browser.close();
server.close();
fs.writeFileSync(path.join(opts.out, "report.json"), JSON.stringify(report, null, 2));
const failed = report.checks.filter((c) => !c.ok).length;
console.log(`${report.checks.length - failed} passed, ${failed} failed (report: ${path.join(opts.out, "report.json")})`);
process.exit(failed ? 1 : 0);
