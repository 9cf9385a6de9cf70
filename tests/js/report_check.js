#!/usr/bin/env node
// Open an HTML file in headless Chromium (DevTools protocol over `ws`) and report what a person
// would see: every image loaded or not, console messages, page errors, every request the page
// made, and a full-page screenshot. Used by tests/test_report_html.py.
//
//   node report_check.js CHROMIUM FILE.html SCREENSHOT.png USER_DATA_DIR
// Prints one JSON object.
"use strict";

const { spawn } = require("child_process");
const fs = require("fs");
const http = require("http");
const path = require("path");
const WebSocket = require("ws");

const [chromium, htmlFile, shotFile, userDataDir] = process.argv.slice(2);
const FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
  "--disable-background-networking", "--disable-component-update", "--disable-sync",
  // no network at all: every name fails to resolve and every proxy-able request goes nowhere
  "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
  "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0", `--user-data-dir=${userDataDir}`,
  "--window-size=1200,1600", "about:blank"];

const out = { images: [], console: [], exceptions: [], logEntries: [], requests: [], failedRequests: [] };
const proc = spawn(chromium, FLAGS, { stdio: ["ignore", "ignore", "pipe"] });
let stderr = "";
proc.stderr.on("data", (d) => { stderr += d; });
const hardStop = setTimeout(() => fail("timeout"), 60000);

function fail(why) {
  out.error = why;
  out.chromiumStderr = stderr.slice(-2000);
  done();
}
function done() {
  clearTimeout(hardStop);
  try { proc.kill("SIGKILL"); } catch (e) { /* gone */ }
  process.stdout.write(JSON.stringify(out) + "\n", () => process.exit(0));
}

function waitPort(t0) {
  const f = path.join(userDataDir, "DevToolsActivePort");
  if (fs.existsSync(f)) {
    const port = fs.readFileSync(f, "utf8").split("\n")[0].trim();
    if (port) return Promise.resolve(port);
  }
  if (Date.now() - t0 > 30000) return Promise.reject(new Error("no DevToolsActivePort"));
  return new Promise((r) => setTimeout(r, 100)).then(() => waitPort(t0));
}

function getJson(url) {
  return new Promise((resolve, reject) => {
    http.get(url, (res) => {
      let b = "";
      res.on("data", (d) => { b += d; });
      res.on("end", () => { try { resolve(JSON.parse(b)); } catch (e) { reject(e); } });
    }).on("error", reject);
  });
}

async function main() {
  const port = await waitPort(Date.now());
  let pages = [];
  for (let i = 0; i < 50 && !pages.length; i++) {
    pages = (await getJson(`http://127.0.0.1:${port}/json/list`)).filter((p) => p.type === "page");
    if (!pages.length) await new Promise((r) => setTimeout(r, 100));
  }
  const ws = new WebSocket(pages[0].webSocketDebuggerUrl, { perMessageDeflate: false, maxPayload: 1 << 30 });
  await new Promise((r, j) => { ws.on("open", r); ws.on("error", j); });
  let id = 0;
  const pending = new Map();
  const waiters = [];
  ws.on("message", (raw) => {
    const m = JSON.parse(raw);
    if (m.id && pending.has(m.id)) {
      pending.get(m.id)(m);
      pending.delete(m.id);
      return;
    }
    if (m.method === "Runtime.consoleAPICalled") {
      out.console.push({ type: m.params.type, text: m.params.args.map((a) => a.value ?? a.description).join(" ") });
    } else if (m.method === "Runtime.exceptionThrown") {
      out.exceptions.push(m.params.exceptionDetails.text);
    } else if (m.method === "Log.entryAdded") {
      out.logEntries.push({ level: m.params.entry.level, source: m.params.entry.source, text: m.params.entry.text });
    } else if (m.method === "Network.requestWillBeSent") {
      out.requests.push(m.params.request.url.slice(0, 120));
    } else if (m.method === "Network.loadingFailed") {
      out.failedRequests.push(m.params.errorText);
    }
    for (const w of waiters.splice(0)) w(m);
  });
  const send = (method, params = {}) => new Promise((resolve) => {
    const i = ++id;
    pending.set(i, resolve);
    ws.send(JSON.stringify({ id: i, method, params }));
  });
  const event = (name) => new Promise((resolve) => {
    const check = (m) => (m.method === name ? resolve(m) : waiters.push(check));
    waiters.push(check);
  });
  for (const d of ["Runtime", "Log", "Network", "Page"]) await send(`${d}.enable`);
  const loaded = event("Page.loadEventFired");
  await send("Page.navigate", { url: "file://" + path.resolve(htmlFile) });
  await loaded;
  await new Promise((r) => setTimeout(r, 300));
  const ev = await send("Runtime.evaluate", {
    returnByValue: true,
    expression: `({title: document.title, text: document.body.innerText.length,
      tables: document.querySelectorAll("table").length,
      images: Array.from(document.images).map(i => ({complete: i.complete, w: i.naturalWidth, h: i.naturalHeight,
        src: i.src.slice(0, 30), alt: i.alt}))})`,
  });
  Object.assign(out, ev.result.result.value);
  const shot = await send("Page.captureScreenshot", { format: "png", captureBeyondViewport: true });
  fs.writeFileSync(shotFile, Buffer.from(shot.result.data, "base64"));
  out.screenshot = shotFile;
  ws.close();
  done();
}
main().catch((e) => fail(String(e && e.stack ? e.stack : e)));
