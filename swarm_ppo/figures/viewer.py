"""The interactive 3D episode viewer: one self-contained HTML file (`python -m swarm_ppo.plot ... --html FILE`).

plotly draws it, and plotly.js (4.8 MB) is written into the file, so it opens offline from disk with no server.
Each episode is one panel (a plotly 3D scene), side by side; the CLI puts several controllers there on the
same map and start set. What the figure holds comes from Python; what moves is the page's script:

- the static traces of a panel (`_panel_traces`): the optimal path, the target, the start positions, and with
  env.flow_strength the flow field (plotly cones of each voxel's expected carry per step, at most `FLOW_CONES`
  of the moving voxels, evenly thinned; its own toggle, `FLOW_LAYER`);
- the obstacles: the page builds one mesh per structure from the map's voxel labels, the exposed voxel faces
  merged into rectangles, so that the cut along an axis rebuilds them in the browser. A structure is a
  face-connected component of obstacle voxels (a blob, a building, the rock around a vessel);
- the particles, their trails and the collisions so far, at the time slider's step, from the positions that
  `plot.rollout_trajectory` recorded from the env: the file holds them as integers, and the scene shows
  exactly those (the browser test in tests/test_viewer.py reads them back).
"""

from __future__ import annotations

import base64
import functools
import html
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_ppo.core.atomic import atomic_write, strict_json
from swarm_ppo.core.config import EnvConfig
from swarm_ppo.core.moves import move_set
from swarm_ppo.figures.plot import Episode, particle_colors, thinned_flow

MAX_VOXELS = 2**22  # 161^3: the file holds a byte per voxel (5.6 MB in base64 there), and the page meshes them all
MAX_STRUCTURES = 12  # toggles: one for each of the largest structures, the last one for all the smaller ones
# (role, label of its toggle): the traces of every panel, in this order
LAYERS = (("obstacles", "obstacles"), ("path", "optimal path"), ("target", "target"), ("starts", "starts"),
          ("trails", "trails"), ("particles", "particles"), ("collisions", "collisions"))
FLOW_LAYER = ("flow", "flow")  # a layer only where an episode has a flow field
FLOW_CONES = 1500
PLOT_ID = "swarm-viewer-plot"
PIXEL_RATIO_OPTION = "plotGlPixelRatio: pixelRatio"  # the page's resolution option (bench viewer --double-resolution)


@dataclass(repr=False)
class ViewerPage:
    """The viewer's HTML; a notebook shows it inline (in an iframe, so that several pages never share ids)."""

    html: str
    height: int = 720  # pixels, inline in a notebook

    def __repr__(self) -> str:  # not the 5 MB of HTML
        return f"ViewerPage({len(self.html.encode()) / 1e6:.1f} MB of HTML)"

    def write(self, out: str | Path) -> Path:
        """Write the file atomically; returns its path."""
        with atomic_write(out) as fh:
            fh.write(self.html.encode())
        return Path(out)

    def _repr_html_(self) -> str:
        return (f'<iframe srcdoc="{html.escape(self.html)}" style="width:100%; height:{self.height}px; border:0">'
                "</iframe>")


def check_map_size(size: Sequence[int]) -> None:
    voxels = int(np.prod(size))
    if voxels > MAX_VOXELS:
        raise ValueError(f"the viewer draws maps of at most {MAX_VOXELS:,} voxels, but this one has {voxels:,} "
                         f"({'x'.join(map(str, size))}); crop or down-sample it (data.crop, data.size)")


def structures(obstacles: np.ndarray) -> tuple[np.ndarray, list[str], list[int]]:
    """Voxel labels (X, Y, Z) uint8 of the obstacles (X, Y, Z) bool: 0 is free, 1..K a structure (a face-connected
    component), the largest first; beyond `MAX_STRUCTURES` components the smallest share label K. Returns the
    labels, each label's name and its number of voxels."""
    from scipy import ndimage

    components, count = ndimage.label(obstacles)
    sizes = np.bincount(components.ravel(), minlength=count + 1)[1:]
    keep = count if count <= MAX_STRUCTURES else MAX_STRUCTURES - 1  # components with a label of their own
    rank = np.zeros(count + 1, dtype=np.uint8)
    rank[np.argsort(-sizes, kind="stable") + 1] = np.minimum(np.arange(count), keep) + 1
    labels = rank[components]
    names = [f"structure {i + 1}" for i in range(keep)] + ([f"{count - keep} smaller ones"] if count > keep else [])
    return labels, names, np.bincount(labels.ravel(), minlength=len(names) + 1)[1:].tolist()


def _rgb(color) -> str:
    return "rgb({}, {}, {})".format(*(round(255 * c) for c in color[:3]))


def _move_name(move: np.ndarray) -> str:
    return "".join(f"{'+' if d > 0 else '-'}{axis}" for axis, d in zip("xyz", move, strict=True) if d)


def _map_data(obstacles: np.ndarray) -> dict:
    from plotly.colors import sample_colorscale

    check_map_size(obstacles.shape)
    labels, names, sizes = structures(obstacles)
    colors = sample_colorscale("Blues", np.linspace(0.75, 0.45, len(sizes)).tolist()) if sizes else []
    return {"size": list(obstacles.shape), "labels": base64.b64encode(labels.tobytes()).decode(),  # C order: x, y, z
            "structures": [{"name": n, "voxels": v, "color": c} for n, v, c in zip(names, sizes, colors, strict=True)]}


def _panel_data(label: str, episode: Episode, map_id: int) -> dict:
    return {"label": label, "map": map_id, "positions": episode.positions.tolist(),  # (T+1, P, 3)
            "actions": episode.actions.tolist(), "rewards": episode.rewards.astype(float).tolist(),
            "hits": np.argwhere(episode.hits).tolist(),  # (step index, particle) of each collision
            "reachedAll": episode.reached_all, "target": episode.target.tolist(),
            "colors": [_rgb(c) for c in particle_colors(episode.positions.shape[1])]}


def _panel_traces(episode: Episode, panel: int, colors: list[str], structures: list[dict],
                  flow_layer: bool = False) -> list:
    """The traces of one panel: a mesh per structure of its map, then the other `LAYERS` (and the flow's, where
    `flow_layer`: a panel without a field gets an empty one). The page fills in the meshes and the moving
    traces."""
    import plotly.graph_objects as go

    scene = "scene" if panel == 0 else f"scene{panel + 1}"

    def meta(role, **more):
        return {"meta": {"panel": panel, "role": role, **more}, "scene": scene, "showlegend": False}

    def xyz(points: np.ndarray) -> dict:  # plain lists: the JSON of numpy int64 arrays has no plotly.js dtype
        return dict(zip("xyz", points.reshape(-1, 3).T.tolist(), strict=True))

    start = episode.positions[0]
    flow = []
    if flow_layer:
        at, carry = thinned_flow(episode.flow, FLOW_CONES)
        flow = [go.Cone(**xyz(at), **dict(zip("uvw", carry.T.tolist(), strict=True)), anchor="tail",
                        sizemode="absolute", sizeref=0.6, colorscale="Blues", cmin=0, cmax=1, showscale=False,
                        opacity=0.55, hovertemplate="flow at (%{x}, %{y}, %{z}): expected carry per step "
                        "(%{u:.2f}, %{v:.2f}, %{w:.2f})<extra></extra>", **meta("flow"))]
    return [
        *(go.Mesh3d(x=[], y=[], z=[], i=[], j=[], k=[], color=s["color"], flatshading=True, opacity=0.5,
                    lighting={"ambient": 0.55, "diffuse": 0.7, "specular": 0.05}, hoverinfo="skip",
                    **meta("obstacles", structure=i)) for i, s in enumerate(structures)),
        go.Scatter3d(**xyz(episode.path), mode="lines", line={"color": "red", "width": 7},
                     opacity=0.6, hovertemplate="optimal path (%{x}, %{y}, %{z})<extra></extra>", **meta("path")),
        go.Scatter3d(**xyz(episode.target), mode="markers",
                     marker={"size": 11, "color": "red", "symbol": "diamond", "line": {"color": "darkred", "width": 2}},
                     hovertemplate="target t (%{x}, %{y}, %{z})<extra></extra>", **meta("target")),
        go.Scatter3d(**xyz(start), mode="markers",
                     marker={"size": 7, "color": colors, "symbol": "circle-open"},
                     text=[f"start of particle {p + 1}" for p in range(len(start))],
                     hovertemplate="%{text} (%{x}, %{y}, %{z})<extra></extra>", **meta("starts")),
        go.Scatter3d(x=[], y=[], z=[], mode="lines", line={"width": 4}, hovertemplate="%{text}<extra></extra>",
                     connectgaps=False, **meta("trails")),
        go.Scatter3d(x=[], y=[], z=[], mode="markers", hovertemplate="%{text}<extra></extra>",
                     marker={"color": colors, "line": {"color": "darkgreen", "width": 1}}, **meta("particles")),
        go.Scatter3d(x=[], y=[], z=[], mode="markers", hovertemplate="%{text}<extra></extra>",
                     marker={"size": 8, "color": "darkorange", "symbol": "x"}, **meta("collisions")),
        *flow,
    ]


def _figure(runs: Sequence[tuple[str, Episode]], panels: list[dict], maps: list[dict], flow_layer: bool):
    import plotly.graph_objects as go

    fig = go.Figure()
    n = len(runs)
    for k, (_, episode) in enumerate(runs):
        fig.add_traces(_panel_traces(episode, k, panels[k]["colors"], maps[panels[k]["map"]]["structures"],
                                     flow_layer))
        size = np.array(episode.obstacles.shape)
        # voxel (i, j, k) is the unit cube around (i, j, k); the box is a little wider, so that the faces on the
        # map's boundary do not fight the axes' background planes for depth
        axes = {f"{a}axis": {"range": [-0.75, s - 0.25], "title": {"text": a}, "showspikes": False}
                for a, s in zip("xyz", size, strict=True)}
        fig.update_layout({f"scene{k + 1 if k else ''}": {
            **axes, "aspectmode": "manual", "aspectratio": dict(zip("xyz", (size / size.max()).tolist(), strict=True)),
            "domain": {"x": [k / n, (k + 1) / n], "y": [0, 0.9]},  # the page recomputes them when panels hide
            "camera": {"eye": {"x": 1.1, "y": -1.8, "z": 1.0}}}})  # about matplotlib's view in the PNG figures
    fig.update_layout(margin={"l": 0, "r": 0, "t": 0, "b": 0}, uirevision="viewer", hoverlabel={"align": "left"},
                      annotations=[{"x": (k + 0.5) / n, "y": 1, "xref": "paper", "yref": "paper", "yanchor": "top",
                                    "showarrow": False, "text": ""} for k in range(n)])
    return fig


PARTIAL_PLOTLY = Path(__file__).with_name("vendor") / "plotly-gl3d.min.js"  # vendor/README.md: what and from where


def plotly_version(bundle: str) -> str | None:
    """The plotly.js version a bundle's header names ("plotly.js v4.1.1", "plotly.js (gl3d - minified) v4.1.1")."""
    found = re.search(r"plotly\.js(?: \([^)]*\))? v(\d+\.\d+\.\d+)", bundle[:500])
    return found.group(1) if found else None


@functools.cache
def plotly_bundle() -> str:
    """The plotly.js a page embeds: the partial bundle with only the 3D traces (vendor/), a third of the full one's
    size and about 0.8 s sooner drawn in software WebGL, where it is the version the installed plotly package writes
    its figures for; else that package's full bundle."""
    from plotly.offline import get_plotlyjs

    full = get_plotlyjs()
    partial = PARTIAL_PLOTLY.read_text()
    return partial if plotly_version(partial) == plotly_version(full) else full


def viewer_page(runs: Sequence[tuple[str, Episode]], env_cfg: EnvConfig, title: str = "") -> ViewerPage:
    """The viewer of one or several (label, episode) pairs, one panel each; `env_cfg` names their move set and
    obstacle mode (the CLI's episodes share the map and start set; the API takes any)."""
    if not runs:
        raise ValueError("the viewer needs at least one episode")
    grids, panels = [], []
    for label, episode in runs:
        found = next((i for i, m in enumerate(grids) if np.array_equal(m, episode.obstacles)), None)
        if found is None:
            grids.append(episode.obstacles)
        panels.append(_panel_data(label, episode, len(grids) - 1 if found is None else found))
    maps = [_map_data(m) for m in grids]
    moves = move_set(env_cfg.moves)
    flow_layer = any(episode.flow is not None for _, episode in runs)
    layers = (*LAYERS, FLOW_LAYER) if flow_layer else LAYERS
    data = {"maps": maps, "panels": panels, "moves": moves.tolist(), "moveNames": [_move_name(m) for m in moves],
            "obstacleMode": env_cfg.obstacles, "layers": [{"role": r, "name": n} for r, n in layers]}

    def inert(text: str) -> str:  # JSON that cannot end its <script> element
        return text.replace("<", "\\u003c")

    return ViewerPage(_PAGE.format(
        title=html.escape(title or "swarm_ppo episode"), plotlyjs=plotly_bundle(), script=_SCRIPT,
        data=inert(strict_json(data, separators=(",", ":"))), figure=inert(
            _figure(runs, panels, maps, flow_layer).to_json())))


# The page: plotly.js, the episodes and the figure as JSON, and the script that builds the meshes, fills in step 0,
# draws the figure (Plotly.newPlot) and then moves it.
_PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  html, body {{ height: 100%; margin: 0; font: 13px system-ui, sans-serif; }}
  body {{ display: flex; flex-direction: column; }}
  .bar {{ display: flex; flex-wrap: wrap; align-items: center; gap: 4px 14px; padding: 4px 10px; }}
  .bar + .bar {{ border-top: 1px solid #ddd; }}
  #step {{ flex: 1; min-width: 200px; }}
  .swatch {{ display: inline-block; width: 10px; height: 10px; margin-right: 3px; }}
  #{plot_id} {{ flex: 1; min-height: 360px; }}
</style>
</head>
<body>
<div class="bar">
  <b>{title}</b>
  <button id="play" type="button">play</button>
  <input id="step" type="range" min="0" max="0" value="0" aria-label="step">
  <span id="step-label"></span>
  <label>speed <select id="fps"><option>2</option><option selected>8</option><option>24</option></select>
    steps/s</label>
</div>
<div class="bar">
  <label>cut along <select id="cut-axis"><option value="0">x</option><option value="1">y</option>
    <option value="2" selected>z</option></select></label>
  <label>from <input id="cut-lo" type="range" min="0" value="0"></label>
  <label>to <input id="cut-hi" type="range" min="0"></label> <span id="cut-label"></span>
  <label>opacity <input id="opacity" type="range" min="0.1" max="1" step="0.05" value="0.5"></label>
  <label><input id="link" type="checkbox" checked> cameras turn together</label>
</div>
<div class="bar" id="toggles"></div>
<div id="{plot_id}"></div>
<script>window.PlotlyConfig = {{MathJaxConfig: "local"}};</script>
<script>{plotlyjs}</script>
<script type="application/json" id="swarm-viewer-data">{data}</script>
<script type="application/json" id="swarm-viewer-figure">{figure}</script>
<script>{script}</script>
</body>
</html>
""".replace("{plot_id}", PLOT_ID)

# `swarmViewer.ready` turns true once the figure is drawn; `swarmViewer.step` is the step the scene shows, and
# `swarmViewer.faces[k]` the number of voxel faces panel k draws (the merged rectangles' area).
_SCRIPT = r"""
(function () {
"use strict";
const $ = (id) => document.getElementById(id);
const D = JSON.parse($("swarm-viewer-data").textContent), figure = JSON.parse($("swarm-viewer-figure").textContent);
const V = window.swarmViewer = {ready: false, step: -1, faces: []};
for (const m of D.maps) {
  m.labels = Uint8Array.from(atob(m.labels), (c) => c.charCodeAt(0));
  m.shown = m.structures.map(() => true);
}
const layerShown = Object.fromEntries(D.layers.map((l) => [l.role, true]));
const panelShown = D.panels.map(() => true);
const lastStep = Math.max(...D.panels.map((p) => p.actions.length));
const data = figure.data, layout = figure.layout;
const traces = D.panels.map(() => ({obstacles: []}));  // trace indices of each panel, by role
data.forEach((trace, i) => {
  const {panel, role, structure} = trace.meta;
  if (role === "obstacles") traces[panel].obstacles[structure] = i; else traces[panel][role] = i;
});
let gd = null, revision = 0, timer = null;

// ---------------------------------------------------------------- obstacles
// The exposed faces of the voxels inside the cut, merged into rectangles per slice (greedy meshing), one mesh per
// structure. Structures never share a face (each is a face-connected component), so hiding one exposes nothing.
function obstacleMeshes(m, axis, lo, hi) {
  const size = m.size, [X, Y, Z] = size, stride = [Y * Z, Z, 1], L = m.labels;
  const inside = new Uint8Array(L.length);
  for (let v = 0; v < L.length; v++) {
    const c = axis === 0 ? Math.floor(v / (Y * Z)) : axis === 1 ? Math.floor(v / Z) % Y : v % Z;
    inside[v] = c >= lo && c <= hi ? L[v] : 0;
  }
  const meshes = m.structures.map(() => ({x: [], y: [], z: [], i: [], j: [], k: [], area: 0}));
  for (let a = 0; a < 3; a++) {
    const u = (a + 1) % 3, w = (a + 2) % 3, nu = size[u], nw = size[w], mask = new Uint8Array(nu * nw);
    for (const s of [-1, 1]) for (let c = 0; c < size[a]; c++) {
      const open = c + s >= 0 && c + s < size[a];  // the neighbouring slice is inside the map
      for (let p = 0; p < nu; p++) for (let q = 0; q < nw; q++) {
        const v = c * stride[a] + p * stride[u] + q * stride[w];
        mask[p * nw + q] = inside[v] && !(open && inside[v + s * stride[a]]) ? inside[v] : 0;
      }
      for (let p = 0; p < nu; p++) for (let q = 0; q < nw;) {
        const l = mask[p * nw + q];
        if (!l) { q++; continue; }
        let width = 1, height = 1;
        while (q + width < nw && mask[p * nw + q + width] === l) width++;
        grow: while (p + height < nu) {
          for (let r = 0; r < width; r++) if (mask[(p + height) * nw + q + r] !== l) break grow;
          height++;
        }
        for (let h = 0; h < height; h++) mask.fill(0, (p + h) * nw + q, (p + h) * nw + q + width);
        const mesh = meshes[l - 1], base = mesh.x.length, corner = [0, 0, 0];
        for (const [du, dw] of [[0, 0], [height, 0], [height, width], [0, width]]) {
          corner[a] = c + 0.5 * s; corner[u] = p + du - 0.5; corner[w] = q + dw - 0.5;
          mesh.x.push(corner[0]); mesh.y.push(corner[1]); mesh.z.push(corner[2]);
        }
        mesh.i.push(base, base); mesh.j.push(base + 1, base + 2); mesh.k.push(base + 2, base + 3);
        mesh.area += width * height;
        q += width;
      }
    }
  }
  return meshes;
}

function fillObstacles() {
  const axis = Number($("cut-axis").value), lo = Number($("cut-lo").value), hi = Number($("cut-hi").value);
  $("cut-label").textContent = `${"xyz"[axis]} = ${lo}..${hi}`;
  const meshes = D.maps.map((m) => obstacleMeshes(m, axis, lo, hi));
  D.panels.forEach((P, k) => {
    meshes[P.map].forEach((mesh, l) => {
      const {x, y, z, i, j, k: kk} = mesh;
      Object.assign(data[traces[k].obstacles[l]], {x, y, z, i, j, k: kk});
    });
  });
  V.meshes = meshes;
  countFaces();
}

function countFaces() {
  D.panels.forEach((P, k) => {
    const m = D.maps[P.map];
    V.faces[k] = V.meshes[P.map].reduce((n, mesh, l) => n + (m.shown[l] ? mesh.area : 0), 0);
  });
}

function setOpacity() {
  for (const t of traces) for (const i of t.obstacles) data[i].opacity = Number($("opacity").value);
}

function setCutRange() {
  const axis = Number($("cut-axis").value), top = Math.max(...D.maps.map((m) => m.size[axis])) - 1;
  for (const id of ["cut-lo", "cut-hi"]) $(id).max = top;
  $("cut-lo").value = 0; $("cut-hi").value = top;
}

// ---------------------------------------------------------------- the moving traces at one step
const fmt = (r) => r === null ? "not a number" : String(Number(r.toPrecision(5)));
const at = (q) => `(${q[0]}, ${q[1]}, ${q[2]})`;
function stepText(P, s) {
  if (s === 0) return "start";
  const a = P.actions[s - 1];
  return `step ${s}: action ${a} (${D.moveNames[a]}), reward ${fmt(P.rewards[s - 1])}`;
}

function fillStep(t) {
  D.panels.forEach((P, k) => {
    const T = P.actions.length, s = Math.min(t, T), now = P.positions[s], N = now.length;
    const stack = {};
    for (const q of now) stack[q] = (stack[q] || 0) + 1;
    const particles = data[traces[k].particles];
    Object.assign(particles, {
      x: now.map((q) => q[0]), y: now.map((q) => q[1]), z: now.map((q) => q[2]),
      text: now.map((q, p) => `${P.label}<br>particle ${p + 1} at ${at(q)}` +
                              (stack[q] > 1 ? `, ${stack[q]} particles on this voxel` : "") + `<br>${stepText(P, s)}`),
    });
    particles.marker.size = now.map((q) => 6 + 3 * Math.sqrt(stack[q] - 1));  // a stack shows as a larger marker
    const trail = {x: [], y: [], z: [], text: [], color: []};
    for (let p = 0; p < N; p++) {
      for (let r = 0; r <= s; r++) {
        const q = P.positions[r][p];
        trail.x.push(q[0]); trail.y.push(q[1]); trail.z.push(q[2]); trail.color.push(P.colors[p]);
        trail.text.push(`particle ${p + 1} at ${at(q)}<br>${stepText(P, r)}`);
      }
      trail.x.push(null); trail.y.push(null); trail.z.push(null); trail.color.push(P.colors[p]); trail.text.push("");
    }
    const trails = data[traces[k].trails];
    Object.assign(trails, {x: trail.x, y: trail.y, z: trail.z, text: trail.text});
    trails.line.color = trail.color;
    const hits = P.hits.filter(([h]) => h < s), hit = {x: [], y: [], z: [], text: []};
    for (const [h, p] of hits) {
      const q = P.positions[h + 1][p], before = P.positions[h][p], move = D.moves[P.actions[h]];
      const dest = before.map((c, a) => Math.min(Math.max(c + move[a], 0), D.maps[P.map].size[a] - 1));
      hit.x.push(q[0]); hit.y.push(q[1]); hit.z.push(q[2]);
      hit.text.push(`collision of particle ${p + 1} at step ${h + 1}: ` + (D.obstacleMode === "block" ?
        `its move into the obstacle at ${at(dest)} was refused` : `it stands in the obstacle at ${at(q)}`));
    }
    Object.assign(data[traces[k].collisions], hit);
    const tgt = P.target, onT = now.filter((q) => q[0] === tgt[0] && q[1] === tgt[1] && q[2] === tgt[2]).length;
    const end = t <= T ? "" : ` (ended at step ${T}: ${P.reachedAll ? "all delivered" : "time limit"})`;
    const collisions = `${hits.length} collision${hits.length === 1 ? "" : "s"} so far`;
    layout.annotations[k].text = `<b>${P.label.replace(" (", "<br>(")}</b><br>` +  // a long label on two lines
      `step ${s} of ${T}${end} · ${onT}/${N} on t · ${collisions}<br>${stepText(P, s)}`;
  });
  $("step-label").textContent = `step ${t} / ${lastStep}`;
}

// ---------------------------------------------------------------- visibility, panels, cameras
function fillVisibility() {
  const shown = D.panels.map((_, k) => k).filter((k) => panelShown[k]), n = shown.length;
  D.panels.forEach((P, k) => {
    for (const {role} of D.layers) {
      if (role !== "obstacles") data[traces[k][role]].visible = panelShown[k] && layerShown[role];
    }
    traces[k].obstacles.forEach((i, l) => {
      data[i].visible = panelShown[k] && layerShown.obstacles && D.maps[P.map].shown[l];
    });
    const place = shown.indexOf(k), scene = layout[k ? `scene${k + 1}` : "scene"];
    scene.domain = place < 0 ? {x: [0, 0.001], y: [0, 0.001]} : {x: [place / n, (place + 1) / n], y: [0, 0.9]};
    Object.assign(layout.annotations[k], {visible: place >= 0, x: (place + 0.5) / Math.max(n, 1)});
  });
  countFaces();
}

function redraw() {
  layout.datarevision = ++revision;  // tells Plotly.react that arrays changed in place
  return Plotly.react(gd, data, layout);
}

function showStep(t) {
  fillStep(t);
  return redraw().then(() => { V.step = t; });
}

function linkCameras() {
  let busy = false;
  gd.on("plotly_relayout", (event) => {
    const key = Object.keys(event).find((k) => /^scene\d*\.camera$/.test(k));
    if (busy || !key || !$("link").checked) return;
    busy = true;
    const update = {};
    for (const k of D.panels.keys()) {
      const camera = `${k ? `scene${k + 1}` : "scene"}.camera`;
      if (camera !== key) update[camera] = event[key];
    }
    Plotly.relayout(gd, update).then(() => { busy = false; });
  });
}

function checkbox(label, onChange, color) {
  const box = document.createElement("label"), input = document.createElement("input");
  input.type = "checkbox"; input.checked = true;
  input.addEventListener("change", () => { onChange(input.checked); fillVisibility(); redraw(); });
  box.append(input);
  if (color) {
    const swatch = document.createElement("span");
    swatch.className = "swatch"; swatch.style.background = color;
    box.append(swatch);
  }
  box.append(label);
  return box;
}

function buildToggles() {
  const bar = $("toggles");
  const group = (title) => { const b = document.createElement("b"); b.textContent = title; bar.append(b); };
  group("show:");
  for (const {role, name} of D.layers) bar.append(checkbox(name, (on) => { layerShown[role] = on; }));
  D.maps.forEach((m, i) => {
    if (m.structures.length) group(D.maps.length > 1 ? `structures of map ${i + 1}:` : "structures:");
    m.structures.forEach((s, l) => bar.append(checkbox(`${s.name} (${s.voxels} voxels)`,
                                                       (on) => { m.shown[l] = on; }, s.color)));
  });
  if (D.panels.length > 1) {
    group("panels:");
    D.panels.forEach((P, k) => bar.append(checkbox(P.label, (on) => { panelShown[k] = on; })));
  }
}

function play() {
  if (timer) { clearInterval(timer); timer = null; $("play").textContent = "play"; return; }
  if (Number($("step").value) >= lastStep) $("step").value = 0;
  $("play").textContent = "pause";
  let busy = false;
  timer = setInterval(() => {
    const t = Number($("step").value);
    if (t >= lastStep) { play(); return; }
    if (busy) return;  // a slow renderer skips ticks rather than queueing them
    busy = true;
    $("step").value = t + 1;
    showStep(t + 1).then(() => { busy = false; });
  }, 1000 / Number($("fps").value));
}

$("step").max = lastStep;
$("step").addEventListener("input", () => showStep(Number($("step").value)));
$("play").addEventListener("click", play);
$("fps").addEventListener("change", () => { if (timer) { play(); play(); } });
$("cut-axis").addEventListener("change", () => { setCutRange(); fillObstacles(); redraw(); });
for (const id of ["cut-lo", "cut-hi"]) $(id).addEventListener("input", () => {
  const other = $(id === "cut-lo" ? "cut-hi" : "cut-lo");
  if (Number($("cut-lo").value) > Number($("cut-hi").value)) other.value = $(id).value;
  fillObstacles();
  redraw();
});
$("opacity").addEventListener("input", () => { setOpacity(); redraw(); });
buildToggles();
setCutRange();
fillObstacles();
fillStep(0);
gd = $("swarm-viewer-plot");
// plotly draws a 3D scene at twice the screen's resolution by default (for sharp image export); at the screen's
// own, a 1x screen's scene is a quarter of the pixels, which a software WebGL (SwiftShader) draws ~0.9 s sooner
// at load (docs/performance.md), its edges still smoothed by the context's antialiasing
const pixelRatio = Math.min(Math.max(window.devicePixelRatio || 1, 1), 4);  // plotly's bounds for it
Plotly.newPlot(gd, data, layout, {displaylogo: false, responsive: true, PIXEL_RATIO_OPTION}).then(() => {
  linkCameras();
  V.step = 0;
  V.ready = true;
});
})();
""".replace("PIXEL_RATIO_OPTION", PIXEL_RATIO_OPTION)
