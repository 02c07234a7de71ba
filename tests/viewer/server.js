// A static server for the host page of Foxglove Studio 1.48.0, on loopback:
//   /              -> www/ (the host page)
//   /assets/...    -> the @foxglove/studio-base@1.48.0 webpack bundle (its assets/)
//   /react/...     -> the react and react-dom 17 UMD builds
//   /layouts/NAME  -> LAYOUTS_DIR (the layout the check opens the files with)
//   /files/NAME    -> FILES_DIR (the MCAP files; Range requests, which the remote-file reader needs)
const http = require("http"), fs = require("fs"), path = require("path");
const ROOT = __dirname;
const mounts = [
  ["/assets/", path.join(ROOT, "node_modules/@foxglove/studio-base/assets")],
  ["/react/", path.join(ROOT, "node_modules")],
  ["/layouts/", process.env.LAYOUTS_DIR],
  ["/files/", process.env.FILES_DIR],
  ["/", path.join(ROOT, "www")],
].filter(([, dir]) => dir);
const types = { ".html": "text/html", ".js": "application/javascript", ".wasm": "application/wasm",
  ".json": "application/json", ".png": "image/png", ".ttf": "font/ttf", ".mcap": "application/octet-stream" };
function serve(req, res) {
  const url = new URL(req.url, "http://x");
  let p = decodeURIComponent(url.pathname);
  if (p === "/") p = "/index.html";
  const m = mounts.find(([pre]) => p.startsWith(pre));
  if (!m) { res.writeHead(404); return res.end("not found"); }
  const file = path.join(m[1], path.normalize(p.slice(m[0].length)));
  if (!file.startsWith(m[1])) { res.writeHead(403); return res.end(); }
  fs.stat(file, (err, st) => {
    if (err || !st.isFile()) { console.log("404", req.method, req.url); res.writeHead(404); return res.end("not found"); }
    const headers = { "Content-Type": types[path.extname(file)] || "application/octet-stream",
      "Accept-Ranges": "bytes", "Access-Control-Allow-Origin": "*", "Cache-Control": "no-store" };
    const range = req.headers.range && /bytes=(\d*)-(\d*)/.exec(req.headers.range);
    if (range) {
      const start = range[1] ? +range[1] : st.size - +range[2];
      const end = range[1] && range[2] ? Math.min(+range[2], st.size - 1) : st.size - 1;
      res.writeHead(206, { ...headers, "Content-Range": `bytes ${start}-${end}/${st.size}`, "Content-Length": end - start + 1 });
      if (req.method === "HEAD") return res.end();
      return fs.createReadStream(file, { start, end }).pipe(res);
    }
    res.writeHead(200, { ...headers, "Content-Length": st.size });
    if (req.method === "HEAD") return res.end();
    fs.createReadStream(file).pipe(res);
  });
}
const port = +(process.env.PORT || 0);
// Port 0: the system picks a free one, and the first line says which.
http.createServer(serve).listen(port, "127.0.0.1", function () {
  console.log(`serving on http://127.0.0.1:${this.address().port}`);
});
