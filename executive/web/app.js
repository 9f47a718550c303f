// The operator page: start a handover, watch the camera, the cell and the tree, stop it.
// Vanilla JS, no external resources. The token comes from the page's own URL (?token=...)
// and is sent as an Authorization header on every request; images are fetched with it and
// shown through blob URLs (an <img src> could not send the header).
"use strict";

(function () {
  const POLL_MS = 300; // sessions, tree, tables
  const IMAGE_MS = 120; // the camera and the scene: new images at up to ~8 per second
  const SVG_MS = 1000; // the Graphviz drawing, at most once a second
  const token = new URLSearchParams(window.location.search).get("token") || "";
  const $ = (id) => document.getElementById(id);
  const KIND_MARK = { sequence: "→", selector: "?", parallel: "⇉", composite: "□",
    decorator: "◇", leaf: "•" };

  let treeVersion = -1;
  let svgVersion = -1;
  let svgAt = 0;
  let svgMissing = false;
  let current = null; // id of the running session
  let shown = null; // id of the session shown (running, or the last one)
  let viewerUrl = null;
  let viewerSession = null;
  const images = {
    frame: { path: "/frame.jpg", img: "frame", none: "no-frame", version: 0, url: null },
    scene: { path: "/scene.jpg", img: "scene", none: "no-scene", version: 0, url: null },
  };
  let svgUrl = null;

  function notice(text) {
    $("notice").textContent = text || "";
  }

  function fmt(x, digits) {
    return typeof x === "number" && isFinite(x) ? x.toFixed(digits) : "-";
  }

  function el(tag, text, cls) {
    const e = document.createElement(tag);
    if (text !== undefined && text !== null) {
      e.textContent = String(text);
    }
    if (cls) {
      e.className = cls;
    }
    return e;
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
      pace: parseFloat($("pace").value),
    };
    if ($("person").value) {
      body.person = $("person").value;
    }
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

  async function download(sessionId, name) {
    try {
      const res = await blob("/sessions/" + encodeURIComponent(sessionId) + "/files/" +
        encodeURIComponent(name));
      const url = URL.createObjectURL(await res.blob());
      const a = document.createElement("a");
      a.href = url;
      a.download = sessionId + "-" + name;
      document.body.appendChild(a);
      a.click();
      a.remove();
      setTimeout(function () { URL.revokeObjectURL(url); }, 10000);
    } catch (e) {
      notice("download failed: " + e.message);
    }
  }

  // --- rendering ----------------------------------------------------------------------------
  function bounds(entry) {
    const p = entry.params || {};
    if (p.num_attempts !== undefined) {
      return "up to " + p.num_attempts + (p.num_attempts === 1 ? " try" : " tries");
    }
    if (p.timeout_s !== undefined) {
      return p.timeout_s + " s bound";
    }
    return "";
  }

  function renderTree(tree) {
    const byPath = {};
    let root = null;
    tree.structure.forEach(function (entry) {
      byPath[entry.path] = entry;
      if (entry.parent === null || entry.parent === undefined) {
        root = entry;
      }
    });
    const activity = tree.activity || {};
    const kinds = tree.kinds || {};
    function item(entry) {
      const li = document.createElement("li");
      const status = tree.statuses[entry.path] || "INVALID";
      li.setAttribute("data-path", entry.path);
      li.setAttribute("data-status", status);
      if (tree.stopped_at === entry.path) {
        li.setAttribute("data-stopped", "true");
      }
      const kind = kinds[entry.path] || "leaf";
      li.setAttribute("data-kind", kind);
      const line = el("div", null, "line"); // one line: the message cut, whole in its title
      const node = el("span", (KIND_MARK[kind] || "") + " " + entry.name, "node");
      node.title = entry.type + ": " + status;
      line.appendChild(node);
      const b = bounds(entry);
      if (b) {
        line.appendChild(el("span", b, "bounds"));
      }
      const a = activity[entry.path];
      if (a && a.runs) {
        const ran = el("span", "×" + a.runs + " " + fmt(a.sim_s, 2) + " s", "ran");
        ran.title = a.runs + (a.runs === 1 ? " run" : " runs") + ", " + fmt(a.sim_s, 2) +
          " s of simulated time running";
        line.appendChild(ran);
      }
      const message = tree.messages[entry.path];
      if (message) {
        const msg = el("span", message, "msg");
        msg.title = message;
        line.appendChild(msg);
      }
      li.appendChild(line);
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
      ", seed " + s.seed + ", person " + s.person + ", pace " + s.pace + ")" : "-";
    $("state").textContent = s ? s.status : "idle";
    let step = "-";
    if (s && s.step) {
      step = s.step;
      if (s.running && s.running !== s.step) {
        step += " › " + s.running;
      }
      if (s.message) {
        step += ": " + s.message;
      }
    }
    $("step").textContent = step;
    $("sim-time").textContent = s ? fmt(s.sim_time, 1) + " s" : "-";
    const outcome = s && s.outcome ? s.outcome : "";
    $("outcome").textContent = outcome || "-";
    $("outcome").setAttribute("data-outcome", outcome);
    $("reason").textContent = s && s.reason ? s.reason : "-";
    renderLeaves(s ? s.leaves || [] : []);
    renderSafety(s ? s.safety : null);
  }

  function renderLeaves(rows) {
    const body = $("leaves").querySelector("tbody");
    body.replaceChildren();
    rows.forEach(function (r) {
      const tr = document.createElement("tr");
      tr.setAttribute("data-leaf", r.name);
      tr.appendChild(el("td", r.name, r.depth ? "indent" : ""));
      tr.appendChild(el("td", r.status));
      tr.appendChild(el("td", r.runs, "num"));
      tr.appendChild(el("td", fmt(r.start_s, 2), "num"));
      tr.appendChild(el("td", fmt(r.sim_s, 2), "num"));
      tr.appendChild(el("td", fmt(r.wall_s, 2), "num"));
      tr.appendChild(el("td", r.message));
      body.appendChild(tr);
    });
  }

  const VIOLATION_WORDS = { speed: "commanded over the limit", pushed: "pushed by contact",
    separation: "too close to the body", contact: "unplanned contact" };

  function renderSafety(s) {
    const dl = $("safety-figures");
    const list = $("violations");
    dl.replaceChildren();
    list.replaceChildren();
    function row(name, value, over) {
      const d = document.createElement("div");
      d.appendChild(el("dt", name));
      d.appendChild(el("dd", value, over ? "over" : ""));
      dl.appendChild(d);
    }
    if (!s) {
      row("-", "no figures yet");
      return;
    }
    const lim = s.limits || {};
    row("speed limit", fmt(lim.reduced_speed_m_s, 2) + " m/s within " + fmt(lim.radius_m, 2) +
      " m");
    row("peak tool speed", fmt(s.peak_tool_speed_near_person_m_s, 3) + " m/s measured, " +
      fmt(s.peak_commanded_speed_near_person_m_s, 3) + " m/s commanded",
      s.peak_tool_speed_near_person_m_s > lim.reduced_speed_m_s);
    row("closest to the body", s.min_body_distance_m === null ? "-" :
      fmt(s.min_body_distance_m, 3) + " m (at least " + fmt(lim.min_separation_m, 3) + ")",
      s.min_body_distance_m !== null && s.min_body_distance_m < lim.min_separation_m);
    const n = (s.violations || []).length;
    const stops = s.protective_stops || 0;
    row("findings", n + (n === 1 ? " violation, " : " violations, ") + stops +
      (stops === 1 ? " protective stop" : " protective stops"), n + stops > 0);
    (s.violations || []).forEach(function (v) {
      list.appendChild(el("li", "t = " + fmt(v.t, 2) + " s: " +
        (VIOLATION_WORDS[v.kind] || v.kind) + ", " + v.detail));
    });
  }

  function renderHistory(sessions) {
    const body = $("history").querySelector("tbody");
    body.replaceChildren();
    sessions.filter(function (r) { return r.status === "ended"; }).reverse()
      .forEach(function (r) {
        const tr = document.createElement("tr");
        tr.setAttribute("data-session", r.id);
        tr.appendChild(el("td", r.id));
        tr.appendChild(el("td", r.object + " #" + r.instance + " seed " + r.seed));
        tr.appendChild(el("td", r.person));
        tr.appendChild(el("td", r.outcome));
        tr.appendChild(el("td", fmt(r.sim_time, 1), "num"));
        tr.appendChild(el("td", fmt(r.wall_time, 1), "num"));
        const files = el("td");
        (r.files || []).filter(function (name) {
          return name === "recording.rrd" || name === "session.json";
        }).forEach(function (name) {
          const b = el("button", name);
          b.type = "button";
          b.title = "download " + name;
          b.addEventListener("click", function () { download(r.id, name); });
          files.appendChild(b);
        });
        if (!files.childNodes.length) {
          files.textContent = r.folder ? "-" : "not kept (serve --sessions DIR)";
        }
        tr.appendChild(files);
        body.appendChild(tr);
      });
  }

  async function refreshSvg(version) {
    const now = Date.now();
    if (svgMissing || version === svgVersion || now - svgAt < SVG_MS) {
      return;
    }
    svgAt = now;
    try {
      const res = await blob("/tree.svg");
      const url = URL.createObjectURL(await res.blob());
      let img = $("tree-svg").querySelector("img");
      if (!img) {
        img = document.createElement("img");
        img.alt = "behaviour tree, with a legend of its shapes and colours";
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

  async function refreshImage(which) {
    const im = images[which];
    try {
      const res = await fetch(im.path + "?after=" + im.version,
        { headers: { Authorization: "Bearer " + token } });
      if (res.status === 204) {
        return;
      }
      if (res.status === 404) {
        $(im.img).hidden = true;
        $(im.none).hidden = false;
        return;
      }
      if (!res.ok) {
        return;
      }
      const version = parseInt(res.headers.get("X-Image-Version") || "0", 10);
      const url = URL.createObjectURL(await res.blob());
      $(im.img).src = url;
      $(im.img).hidden = false;
      $(im.none).hidden = true;
      if (im.url) {
        URL.revokeObjectURL(im.url);
      }
      im.url = url;
      im.version = version;
    } catch (e) {
      // the next round tries again
    }
  }

  async function imageLoop() {
    await Promise.all([refreshImage("frame"), refreshImage("scene")]);
    setTimeout(imageLoop, IMAGE_MS);
  }

  function showViewer() {
    if (!viewerUrl || !current || viewerSession === current) {
      return;
    }
    viewerSession = current; // a new session: its own recording stream
    $("rerun").src = viewerUrl;
    $("rerun-view").hidden = false;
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
      renderHistory(o.sessions);
      $("estop-banner").hidden = !o.estop;
      $("handover").disabled = Boolean(current) || o.estop;
      $("abort").disabled = !current;
      if (o.tree_version !== treeVersion) {
        renderTree(await api("GET", "/tree"));
        treeVersion = o.tree_version;
      }
      showViewer();
      await refreshSvg(o.tree_version);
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
      const person = $("person");
      (data.persons || []).forEach(function (name) {
        const opt = document.createElement("option");
        opt.value = name;
        opt.textContent = name.replace(/_/g, " ");
        opt.selected = name === data.person;
        person.appendChild(opt);
      });
      if (data.pace !== undefined) {
        const pace = $("pace");
        let found = false;
        Array.prototype.forEach.call(pace.options, function (opt) {
          if (parseFloat(opt.value) === data.pace) {
            opt.selected = true;
            found = true;
          }
        });
        if (!found) {
          const opt = document.createElement("option");
          opt.value = String(data.pace);
          opt.textContent = data.pace + "x (the service's)";
          opt.selected = true;
          pace.appendChild(opt);
        }
      }
    } catch (e) {
      notice(e.status === 401
        ? "not authorised: open the URL that `handover serve` printed (it ends in ?token=...)"
        : "could not load the objects: " + e.message);
    }
    try {
      viewerUrl = (await api("GET", "/viewer")).url;
    } catch (e) {
      viewerUrl = null;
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
  loadObjects().then(function () {
    poll();
    imageLoop();
  });
})();
