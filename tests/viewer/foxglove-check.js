#!/usr/bin/env node
// A viewer's test of saccade recordings, not saccade's own: opens each file in the real Foxglove
// Studio 1.48.0 (the last open-source release; the @foxglove/studio-base web bundle from npm,
// mounted by www/host.js) in headless Chromium, reads back what the viewer says (the player's
// problems, the start and end time, the topics and their message counts, error notifications,
// the Problems tab) and takes a screenshot with saccade's layout (docs/foxglove-layout.json),
// seeked to the end of the recording.
//
//   node tests/viewer/foxglove-check.js [--layout FILE.json] [--out DIR] [--seek end|start|none]
//        [--source remote|local] [--allow-empty TOPIC,...] [--expect-problem TEXT] FILE.mcap|ws://HOST:PORT...
//
// --source remote (default) opens a file by deep link (the remote-file reader, HTTP range reads);
// local puts it into Studio's own file input, as "Open local file" does.
// A file passes when it loads with no problem, no reported error and no error notification, has a
// duration, and shows every one of saccade's twelve channels with messages on each (but those
// --allow-empty names: a recording made with --record-images none has no search frames).
// --expect-problem turns it round: the file passes only if the viewer reports a problem holding
// TEXT (the check of the check, on a recording the viewer is known to refuse).
// A ws:// URL is a live run (`saccade run --live`): the viewer connects as a Foxglove WebSocket
// client with the same layout, and passes when it shows no problem, all twelve channels advertised,
// and messages on every channel the layout's panels subscribe to after --live-seconds (8).
// Writes DIR/<name>.json, .png and .problems-tab.png (DIR: a new temporary folder unless given);
// prints one line a file ("ok FILE" or "FAILED FILE: why"). Exit status 1 if any file failed.
const { chromium } = require("playwright-core");
const { spawn } = require("child_process");
const fs = require("fs"), os = require("os"), path = require("path");

// saccade's channels, as src/recording/channels.rs names them.
const CHANNELS = ["/saccade/particles", "/saccade/mirror", "/saccade/detections", "/saccade/targets",
  "/saccade/stage", "/saccade/panorama", "/saccade/segmentation", "/saccade/ppm", "/search/image",
  "/search/annotations", "/wide/image", "/wide/annotations"];

const ROOT = __dirname;
const args = process.argv.slice(2);
const opt = { layout: path.join(ROOT, "../../docs/foxglove-layout.json"), seek: "end", source: "remote", timeout: "90",
  "allow-empty": "", "expect-problem": "", "live-seconds": "8" };
// The channels the layout's panels subscribe to: what a live viewer gets.
const SUBSCRIBED = ["/wide/image", "/wide/annotations", "/search/image", "/search/annotations", "/saccade/ppm",
  "/saccade/stage", "/saccade/targets"];
const files = [];
for (let i = 0; i < args.length; i++) {
  if (args[i].startsWith("--")) opt[args[i].slice(2)] = args[++i];
  else files.push(args[i].startsWith("ws://") ? args[i] : path.resolve(args[i]));
}
if (!files.length) {
  console.error("usage: foxglove-check.js [--layout L.json] [--out DIR] [--seek end|start|none] [--allow-empty TOPICS] [--expect-problem TEXT] FILE.mcap...");
  process.exit(2);
}
const scratch = fs.mkdtempSync(path.join(os.tmpdir(), "saccade-viewer-"));
opt.out = opt.out || path.join(scratch, "out");
fs.mkdirSync(opt.out, { recursive: true });
const filesDir = path.join(scratch, "files"), layoutsDir = path.join(scratch, "layouts");
fs.mkdirSync(filesDir);
fs.mkdirSync(layoutsDir);
const layoutName = "saccade.json";
if (opt.layout !== "none") fs.copyFileSync(opt.layout, path.join(layoutsDir, layoutName));
const allowEmpty = new Set(opt["allow-empty"].split(",").filter(Boolean));

// Why a file's report fails the check (none: it passes).
function verdict(report) {
  const why = [];
  if (opt["expect-problem"]) {
    if (!report.problems.some((p) => (p.message || "").includes(opt["expect-problem"])))
      why.push(`no problem holding ${JSON.stringify(opt["expect-problem"])} was reported`);
    return why;
  }
  if (!report.loaded) why.push(`the player is ${report.presence}, not loaded`);
  for (const p of report.problems) why.push(`problem: ${p.message}`);
  for (const e of report.reportedErrors) why.push(`error: ${e.message.split("\n")[0]}`);
  for (const n of report.notifications) why.push(`notification: ${n}`);
  if (report.fatal) why.push(`host page: ${report.fatal.split("\n")[0]}`);
  if (!report.live && !(report.endSec > report.startSec)) why.push(`no duration (start ${report.startSec}, end ${report.endSec})`);
  const topics = new Set((report.topics || []).map((t) => t.name));
  for (const c of CHANNELS) {
    const wanted = !allowEmpty.has(c) && (!report.live || SUBSCRIBED.includes(c));
    if (!topics.has(c)) why.push(`${c} is not shown`);
    else if (wanted && !(report.topicStats?.[c]?.numMessages > 0)) why.push(`${c} shows no message`);
  }
  return why;
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

(async () => {
  const server = spawn(process.execPath, [path.join(ROOT, "server.js")], {
    env: { ...process.env, PORT: "0", FILES_DIR: filesDir, LAYOUTS_DIR: layoutsDir }, stdio: ["ignore", "pipe", "inherit"] });
  const first = await new Promise((r) => server.stdout.once("data", (d) => r(String(d))));
  const base = /http:\/\/127\.0\.0\.1:\d+/.exec(first)[0];
  server.stdout.on("data", (d) => process.stderr.write("[server] " + d));
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
  });
  let failed = false;
  const names = new Set();
  for (const [i, file] of files.entries()) {
    const live = file.startsWith("ws://");
    let name = live ? "live-" + new URL(file).port : path.basename(file, ".mcap");
    if (names.has(name)) name = path.basename(path.dirname(file)) + "-" + name; // e.g. earlier-paper-outdoor-builtin
    names.add(name);
    const served = `${i}-${path.basename(file)}`;
    if (!live) fs.symlinkSync(file, path.join(filesDir, served));
    const context = await browser.newContext({ viewport: { width: 1920, height: 1080 }, timezoneId: "UTC" });
    const page = await context.newPage();
    const consoleLog = [];
    page.on("console", (m) => { if (!/GL Driver Message/.test(m.text())) consoleLog.push(`[${m.type()}] ${m.text()}`.slice(0, 2000)); });
    page.on("pageerror", (e) => consoleLog.push(`[pageerror] ${e.stack || e}`));
    const q = new URLSearchParams(live ? { ds: "foxglove-websocket", "ds.url": file }
      : opt.source === "local" ? {} : { ds: "remote-file", "ds.url": `${base}/files/${encodeURIComponent(served)}` });
    if (opt.layout !== "none") { q.set("layoutFile", `/layouts/${layoutName}`); q.set("layoutId", "saccade"); }
    const url = `${base}/?${q}`;
    const t0 = Date.now();
    await page.goto(url);
    if (!live && opt.source === "local") {
      await page.locator("input[data-puppeteer-file-upload]").setInputFiles(file, { timeout: 60000 });
    }
    // Wait for the player to be PRESENT and the whole file to be preloaded (or an error).
    // Studio 1.48's block loader sometimes leaves the first ~0.1 s (before the initial playhead at
    // start+99 ms) unloaded for minutes; after 8 s without progress we nudge it once by seeking to
    // the start, and after 8 more s we go on (reported as preloadComplete: false, not a failure).
    let probe, lastKey, lastChange = Date.now(), nudged = false;
    const deadline = Date.now() + +opt.timeout * 1000;
    const ranges = (p) => JSON.stringify(p?.last?.progress?.fullyLoadedFractionRanges || []);
    for (;;) {
      probe = await page.evaluate(() => window.__probe && JSON.parse(JSON.stringify(window.__probe)));
      const last = probe && probe.last;
      if (live) {
        // Connected, and the advertisement in: then the panels' subscriptions get their messages.
        if ((last && last.presence === "PRESENT" && last.topics.length >= CHANNELS.length) || probe?.fatal || Date.now() > deadline) break;
        await sleep(500);
        continue;
      }
      const loaded = last && last.presence === "PRESENT" && last.progress && (last.progress.fullyLoadedFractionRanges || []).some((r) => r.start < 1e-6 && r.end >= 0.999);
      if (loaded || (last && last.presence === "ERROR") || probe?.fatal || Date.now() > deadline) break;
      const key = (last && last.presence) + ranges(probe);
      if (key !== lastKey) { lastKey = key; lastChange = Date.now(); }
      if (last && last.presence === "PRESENT" && Date.now() - lastChange > 8000) {
        if (nudged) break;
        nudged = true; lastChange = Date.now();
        await page.evaluate(() => window.__player.seekPlayback(window.__probe.last.startTime));
      }
      await sleep(500);
    }
    const loadSec = (Date.now() - t0) / 1000;
    const loadTimedOut = Date.now() > deadline;
    const preloadComplete = !!(probe?.last?.progress?.fullyLoadedFractionRanges || []).some((r) => r.start < 1e-6 && r.end >= 0.999);
    if (live) await sleep(+opt["live-seconds"] * 1000);
    else if (opt.seek !== "none" && probe?.last?.endTime) {
      await page.evaluate((which) => {
        const s = window.__probe.last;
        window.__player.seekPlayback(which === "start" ? s.startTime : s.endTime);
      }, opt.seek);
    }
    await sleep(5000); // let panels render after the seek
    await page.mouse.move(1919, 1079); // move hover off the panels
    probe = await page.evaluate(() => JSON.parse(JSON.stringify(window.__probe)));
    const ui = await page.evaluate(() => {
      const text = (el) => (el ? el.innerText.replace(/\n+/g, " | ").trim() : undefined);
      const panels = [...document.querySelectorAll(".mosaic-window")].map((w) => text(w));
      const snackbars = [...document.querySelectorAll("#notistack-snackbar, .SnackbarItem-message, [role=alert]")].map(text);
      const dialogs = [...document.querySelectorAll("[role=dialog]")].map(text);
      return { panels, snackbars, dialogs };
    });
    await page.screenshot({ path: path.join(opt.out, name + ".png") });
    // the "Problems" tab of the Data source sidebar, as the user sees it
    let problemsTab;
    try {
      await page.getByRole("tab", { name: /Problems/ }).click({ timeout: 5000 });
      await sleep(500);
      problemsTab = await page.evaluate(() => {
        const panel = [...document.querySelectorAll("[role=tabpanel]")].find((p) => !p.hidden) || document.body;
        return panel.innerText.replace(/\n+/g, " | ").trim();
      });
      await page.screenshot({ path: path.join(opt.out, name + ".problems-tab.png") });
      await page.getByRole("tab", { name: /Topics/ }).click({ timeout: 5000 });
    } catch (e) { problemsTab = "could not open Problems tab: " + e.message.split("\n")[0]; }
    const last = probe.last || {};
    const report = {
      file,
      live,
      viewer: "@foxglove/studio-base@1.48.0 in " + (await browser.version()),
      loaded: last.presence === "PRESENT",
      loadSeconds: loadSec,
      loadTimedOut, // true: --timeout ran out before the player was PRESENT and preloaded, or ERROR
      preloadComplete, // fullyLoadedFractionRanges covers [0, 1]
      preloadNudged: nudged,
      fullyLoadedFractionRanges: last.progress && last.progress.fullyLoadedFractionRanges,
      presence: last.presence,
      problems: probe.problems, // every distinct PlayerProblem the player reported during the run
      problemsTab,
      reportedErrors: probe.reportedErrors,
      notifications: ui.snackbars.filter(Boolean),
      dialogs: ui.dialogs.filter(Boolean),
      startTime: last.startTime, endTime: last.endTime, startSec: last.startSec, endSec: last.endSec,
      currentSecAtScreenshot: last.currentSec,
      topics: last.topics,
      topicStats: last.topicStats,
      saccadeDatatypes: last.saccadeDatatypes,
      layout: probe.layout,
      panelTexts: ui.panels,
      fatal: probe.fatal,
      consoleErrors: consoleLog.filter((l) => /^\[(error|pageerror)\]/.test(l)),
      screenshot: path.join(opt.out, name + ".png"),
    };
    fs.writeFileSync(path.join(opt.out, name + ".json"), JSON.stringify(report, null, 2));
    fs.writeFileSync(path.join(opt.out, name + ".console.log"), consoleLog.join("\n") + "\n");
    const why = verdict(report);
    if (why.length) {
      failed = true;
      console.log(`FAILED ${file}: ${why.join("; ")} (report: ${path.join(opt.out, name + ".json")})`);
    } else if (opt["expect-problem"]) {
      console.log(`ok ${file}: the viewer reports ${report.problems.length} problems, the expected one among them`);
    } else {
      const shown = CHANNELS.filter((c) => report.topicStats?.[c]?.numMessages > 0).length;
      const span = live ? "live" : `${report.startSec.toFixed(3)} to ${report.endSec.toFixed(3)} s`;
      console.log(`ok ${file}: ${span}, ${shown} of 12 channels with messages, no problem`);
    }
    await context.close();
  }
  await browser.close();
  server.kill();
  process.exit(failed ? 1 : 0);
})().catch((e) => { console.error(e); process.exit(2); });
