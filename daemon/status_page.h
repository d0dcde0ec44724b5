// The status page of fvv-captured (GET /): one self-contained HTML page that polls /v1/status
// every second and the cameras' preview JPEGs every two seconds, for a technician at a glance.
// With a bearer token configured it asks for the token once and keeps it for the tab.
#pragma once

#include <string_view>

namespace fvv::daemon {

inline constexpr std::string_view kStatusPageHtml = R"html(<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>fvv-captured</title>
<style>
 body { font: 14px/1.4 system-ui, sans-serif; margin: 0; background: #16181c; color: #e8e8e8; }
 header { padding: 12px 18px; background: #22252b; display: flex; gap: 24px; align-items: baseline; flex-wrap: wrap; }
 header h1 { font-size: 18px; margin: 0; }
 .state { padding: 2px 10px; border-radius: 10px; font-weight: 600; }
 .recording { background: #b3261e; color: white; } .idle { background: #3b3f46; }
 .bad { color: #ff8a80; font-weight: 600; } .ok { color: #9ccc65; }
 main { display: grid; grid-template-columns: repeat(auto-fill, minmax(330px, 1fr)); gap: 14px; padding: 14px; }
 .cam { background: #22252b; border-radius: 8px; padding: 10px; }
 .cam img { width: 100%; aspect-ratio: 4 / 3; object-fit: contain; background: #000; border-radius: 4px; }
 .cam h2 { font-size: 15px; margin: 4px 0 6px; }
 table { width: 100%; border-collapse: collapse; } td { padding: 1px 4px; } td:last-child { text-align: right; font-variant-numeric: tabular-nums; }
 button { font: inherit; padding: 4px 14px; border-radius: 6px; border: 0; cursor: pointer; }
 #error { color: #ff8a80; padding: 0 18px; }
</style></head>
<body>
<header>
 <h1 id="host">fvv-captured</h1>
 <span id="state" class="state idle">…</span>
 <span>session <b id="session">–</b></span>
 <span>take <b id="seconds">0</b> s</span>
 <span>trigger <b id="trigger">–</b></span>
 <span>disk free <b id="disk">–</b></span>
 <span>queue <b id="queue">0</b></span>
 <span><input id="name" placeholder="session name" size="18"> <button id="start">Start take</button> <button id="stop">Stop</button></span>
</header>
<div id="error"></div>
<main id="cams"></main>
<script>
let token = sessionStorage.getItem("fvv-token") || "";
async function api(path, opts = {}) {
  opts.headers = Object.assign({}, opts.headers || {}, token ? {Authorization: "Bearer " + token} : {});
  let r = await fetch(path, opts);
  if (r.status === 401) {
    token = prompt("This capture PC needs its API token:") || "";
    sessionStorage.setItem("fvv-token", token);
    opts.headers.Authorization = "Bearer " + token;
    r = await fetch(path, opts);
  }
  return r;
}
const fmtBytes = b => b > 1e12 ? (b / 1e12).toFixed(2) + " TB" : (b / 1e9).toFixed(1) + " GB";
const cards = {};
function card(c) {
  if (cards[c.id]) return cards[c.id];
  const d = document.createElement("div");
  d.className = "cam";
  d.innerHTML = `<h2>${c.id} <small>${c.backend} ${c.serial} · ${c.width}x${c.height} ${c.pixel_format}</small></h2>
   <img alt="${c.id} preview"><table>
   <tr><td>frames</td><td class="frames"></td></tr><tr><td>synced to disk</td><td class="synced"></td></tr>
   <tr><td>rate</td><td class="rate"></td></tr>
   <tr><td>dropped</td><td class="dropped"></td></tr><tr><td>lost by camera</td><td class="lost"></td></tr>
   <tr><td>reconnects</td><td class="disc"></td></tr></table>`;
  document.getElementById("cams").appendChild(d);
  return cards[c.id] = d;
}
async function refresh() {
  try {
    const r = await api("/v1/status");
    if (!r.ok) throw new Error("status: HTTP " + r.status);
    const s = await r.json();
    document.getElementById("error").textContent = "";
    document.getElementById("host").textContent = "fvv-captured · " + s.host;
    const st = document.getElementById("state");
    st.textContent = s.state; st.className = "state " + s.state;
    document.getElementById("session").textContent = s.session || "–";
    document.getElementById("seconds").textContent = s.take_seconds.toFixed(1);
    document.getElementById("trigger").textContent =
      `${s.trigger.backend} ${s.trigger.role} ${s.trigger.rate_hz} Hz, ${s.trigger.pulses} pulses` +
      (s.trigger.missing ? `, ${s.trigger.missing} missing` : "");
    document.getElementById("disk").textContent = fmtBytes(s.disk_free_bytes);
    document.getElementById("queue").textContent = `${s.recorder.queued} / ${s.recorder.buffers}`;
    for (const c of s.cameras) {
      const d = card(c);
      d.querySelector(".frames").textContent = c.frames;
      d.querySelector(".synced").textContent = c.synced_frames;
      d.querySelector(".rate").textContent = c.rate_fps.toFixed(1) + " / " + c.fps + " fps";
      for (const [k, v] of [["dropped", c.dropped], ["lost", c.lost], ["disc", c.disconnects]]) {
        const e = d.querySelector("." + k); e.textContent = v; e.className = k + (v ? " bad" : " ok");
      }
    }
  } catch (e) { document.getElementById("error").textContent = String(e); }
}
async function thumbs() {
  for (const [id, d] of Object.entries(cards)) {
    const r = await api(`/v1/cameras/${id}/preview.jpg`);
    if (!r.ok) continue;
    const img = d.querySelector("img"), old = img.src;
    img.src = URL.createObjectURL(await r.blob());
    if (old.startsWith("blob:")) URL.revokeObjectURL(old);
  }
}
document.getElementById("start").onclick = async () => {
  const name = document.getElementById("name").value.trim();
  const r = await api("/v1/takes", {method: "POST", headers: {"Content-Type": "application/json"},
                                    body: JSON.stringify(name ? {session: name} : {})});
  if (!r.ok) document.getElementById("error").textContent = (await r.json()).error;
  refresh();
};
document.getElementById("stop").onclick = async () => {
  const r = await api("/v1/takes/stop", {method: "POST"});
  if (!r.ok) document.getElementById("error").textContent = (await r.json()).error;
  refresh();
};
refresh(); thumbs();
setInterval(refresh, 1000); setInterval(thumbs, 2000);
</script>
</body></html>
)html";

}  // namespace fvv::daemon
