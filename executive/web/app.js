// The operator page: start a handover, watch the tree and the camera, stop it.
// Vanilla JS, no external resources. The token comes from the page's own URL (?token=...)
// and is sent as an Authorization header on every request.
"use strict";

(function () {
  const POLL_MS = 300;
  const token = new URLSearchParams(window.location.search).get("token") || "";
  const $ = (id) => document.getElementById(id);

  let treeVersion = -1;
  let frameVersion = -1;
  let svgVersion = -1;
  let svgMissing = false;
  let current = null; // id of the running session
  let shown = null; // id of the session shown (running, or the last one)
  let frameUrl = null;
  let svgUrl = null;

  function notice(text) {
    $("notice").textContent = text || "";
  }

  async function api(method, path, body) {
    const opts = { method: method, headers: { Authorization: "Bearer " + token } };
    if (body !== undefined) {
      opts.headers["Content-Type"] = "application/json";
      opts.body = JSON.stringify(body);
    }
    const res = await fetch(path, opts);
    let data = null;
    const type = res.headers.get("Content-Type") || "";
    if (type.indexOf("application/json") >= 0) {
      data = await res.json();
    }
    if (!res.ok) {
      let detail = data && data.detail !== undefined ? data.detail : res.statusText;
      if (typeof detail !== "string") {
        detail = JSON.stringify(detail);
      }
      const err = new Error(detail);
      err.status = res.status;
      throw err;
    }
    return data;
  }

  async function blob(path) {
    const res = await fetch(path, { headers: { Authorization: "Bearer " + token } });
    if (!res.ok) {
      const err = new Error(res.statusText);
      err.status = res.status;
      throw err;
    }
    return res;
  }

  // --- actions ------------------------------------------------------------------------------
  async function stop() {
    try {
      await api("POST", "/estop");
      notice("emergency stop engaged");
    } catch (e) {
      notice("STOP failed: " + e.message);
    }
    poll();
  }

  async function resetEstop() {
    try {
      await api("POST", "/estop/reset");
      notice("emergency stop reset");
    } catch (e) {
      notice("reset failed: " + e.message);
    }
    poll();
  }

  async function handover() {
    const body = {
      object: $("object").value,
      seed: parseInt($("seed").value, 10) || 0,
      instance: parseInt($("instance").value, 10) || 0,
    };
    try {
      const started = await api("POST", "/sessions", body);
      current = started.id;
      shown = started.id;
      notice("");
    } catch (e) {
      notice(e.message);
    }
    poll();
  }

  async function abort() {
    if (!current) {
      return;
    }
    try {
      await api("POST", "/sessions/" + encodeURIComponent(current) + "/abort");
      notice("abort requested");
    } catch (e) {
      notice("abort failed: " + e.message);
    }
    poll();
  }

  // --- rendering ----------------------------------------------------------------------------
  function renderTree(tree) {
    const byPath = {};
    let root = null;
    tree.structure.forEach(function (entry) {
      byPath[entry.path] = entry;
      if (entry.parent === null || entry.parent === undefined) {
        root = entry;
      }
    });
    function item(entry) {
      const li = document.createElement("li");
      const status = tree.statuses[entry.path] || "INVALID";
      li.setAttribute("data-path", entry.path);
      li.setAttribute("data-status", status);
      const node = document.createElement("span");
      node.className = "node";
      node.textContent = entry.name;
      node.title = entry.type + ": " + status;
      li.appendChild(node);
      const message = tree.messages[entry.path];
      if (message) {
        const msg = document.createElement("span");
        msg.className = "msg";
        msg.textContent = message;
        li.appendChild(msg);
      }
      const children = entry.children || [];
      if (children.length) {
        const ul = document.createElement("ul");
        children.forEach(function (path) {
          if (byPath[path]) {
            ul.appendChild(item(byPath[path]));
          }
        });
        li.appendChild(ul);
      }
      return li;
    }
    const list = $("tree");
    list.replaceChildren(root ? item(root) : document.createTextNode(""));
    list.setAttribute("data-session", tree.session || "");
  }

  function renderSession(s) {
    $("session-id").textContent = s ? s.id + " (" + s.object + ", instance " + s.instance +
      ", seed " + s.seed + ")" : "-";
    $("state").textContent = s ? s.status : "idle";
    $("step").textContent = s && s.step ? s.step + (s.message ? ": " + s.message : "") : "-";
    $("sim-time").textContent = s ? s.sim_time.toFixed(1) + " s" : "-";
    const outcome = s && s.outcome ? s.outcome : "";
    $("outcome").textContent = outcome || "-";
    $("outcome").setAttribute("data-outcome", outcome);
    $("reason").textContent = s && s.reason ? s.reason : "-";
  }

  async function refreshSvg(version) {
    if (svgMissing || version === svgVersion) {
      return;
    }
    try {
      const res = await blob("/tree.svg");
      const url = URL.createObjectURL(await res.blob());
      let img = $("tree-svg").querySelector("img");
      if (!img) {
        img = document.createElement("img");
        img.alt = "behaviour tree";
        $("tree-svg").appendChild(img);
      }
      img.src = url;
      if (svgUrl) {
        URL.revokeObjectURL(svgUrl);
      }
      svgUrl = url;
      svgVersion = version;
    } catch (e) {
      if (e.status === 503) { // no Graphviz on the server: the text tree instead
        svgMissing = true;
      }
    }
    if (svgMissing) {
      try {
        const res = await blob("/tree.txt");
        $("tree-text").textContent = await res.text();
        $("tree-text").hidden = false;
        svgVersion = version;
      } catch (e) {
        // shown on the next poll
      }
    }
  }

  async function refreshFrame(version) {
    if (version === frameVersion) {
      return;
    }
    try {
      const res = await blob("/frame.jpg");
      const url = URL.createObjectURL(await res.blob());
      $("frame").src = url;
      $("frame").hidden = false;
      $("no-frame").hidden = true;
      if (frameUrl) {
        URL.revokeObjectURL(frameUrl);
      }
      frameUrl = url;
    } catch (e) {
      if (e.status === 404) {
        $("frame").hidden = true;
        $("no-frame").hidden = false;
      } else {
        return;
      }
    }
    frameVersion = version;
  }

  // --- polling ------------------------------------------------------------------------------
  let busy = false;
  let timer = null;

  async function poll() {
    if (busy) {
      return;
    }
    busy = true;
    if (timer !== null) {
      clearTimeout(timer);
      timer = null;
    }
    try {
      const o = await api("GET", "/sessions");
      current = o.current;
      if (current) {
        shown = current;
      } else if (!shown && o.sessions.length) {
        shown = o.sessions[o.sessions.length - 1].id;
      }
      const s = o.sessions.find(function (r) { return r.id === shown; }) || null;
      renderSession(s);
      $("estop-banner").hidden = !o.estop;
      $("handover").disabled = Boolean(current) || o.estop;
      $("abort").disabled = !current;
      if (o.tree_version !== treeVersion) {
        renderTree(await api("GET", "/tree"));
        treeVersion = o.tree_version;
      }
      await refreshSvg(o.tree_version);
      await refreshFrame(o.frame_version);
    } catch (e) {
      if (e.status === 401) {
        notice("not authorised: open the URL that `handover serve` printed (it ends in ?token=...)");
      } else {
        notice("service unreachable: " + e.message);
      }
    } finally {
      busy = false;
      timer = setTimeout(poll, POLL_MS);
    }
  }

  async function loadObjects() {
    try {
      const data = await api("GET", "/objects");
      const select = $("object");
      data.objects.forEach(function (name) {
        const opt = document.createElement("option");
        opt.value = name;
        opt.textContent = name;
        select.appendChild(opt);
      });
      select.addEventListener("change", function () {
        const n = data.instances[select.value] || 1;
        $("instance").max = String(n - 1);
      });
    } catch (e) {
      notice(e.status === 401
        ? "not authorised: open the URL that `handover serve` printed (it ends in ?token=...)"
        : "could not load the objects: " + e.message);
    }
  }

  $("stop").addEventListener("click", stop);
  $("reset-estop").addEventListener("click", resetEstop);
  $("handover").addEventListener("click", handover);
  $("abort").addEventListener("click", abort);
  document.addEventListener("keydown", function (ev) {
    if (ev.key === "Escape") { // Esc is a second STOP
      stop();
    }
  });
  if (!token) {
    notice("no token: open the URL that `handover serve` printed (it ends in ?token=...)");
  }
  loadObjects().then(function () { poll(); });
})();
