"""The interactive episode viewer (`plot --html`): what the file holds, the CLI and its one-line errors, and, in a
real headless Chromium (the `browser` tests), that the file opens offline, that its WebGL scene renders, that the
time slider moves it and that the particles it shows are the env's, and what a 40^3 episode costs."""

import base64
import json
import os
import re
import shlex
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from swarm_ppo.core.config import DataConfig, EnvConfig
from swarm_ppo.figures import browser as browser_tools
from swarm_ppo.figures import viewer
from swarm_ppo.figures.plot import main, rollout_trajectory
from swarm_ppo.maps.dataset import generate


def random_walk(seed: int):
    g = torch.Generator().manual_seed(seed)

    def controller(env, obs):
        return torch.randint(0, env.num_actions, (1,), generator=g)

    return controller


def page_data(page: str) -> dict:
    return json.loads(re.search(r'<script type="application/json" id="swarm-viewer-data">(.*?)</script>',
                                page, re.S).group(1))


def page_figure(page: str) -> dict:
    return json.loads(re.search(r'<script type="application/json" id="swarm-viewer-figure">(.*?)</script>',
                                page, re.S).group(1))


def exposed_faces(shown: np.ndarray) -> int:
    """Faces of the voxels `shown` (X, Y, Z) bool that no other shown voxel covers: the mesh the page draws."""
    padded = np.pad(shown, 1)
    inner = (slice(1, -1),) * 3
    return sum(int((padded & ~np.roll(padded, s, a))[inner].sum()) for a in range(3) for s in (1, -1))


@pytest.fixture(scope="module")
def small():
    """Two controllers on one 8^3 map and start set, in pass mode so that particles collide."""
    env_cfg = EnvConfig(num_particles=3, max_steps=20)
    maps = generate(DataConfig(size=[8, 8, 8], max_obstacles=16, max_obstacle_size=5), env_cfg, seed=0, num_maps=2)
    runs = [(f"random walk {seed}", rollout_trajectory(maps, random_walk(seed), 1, env_cfg)) for seed in (0, 1)]
    assert all(episode.hits.any() for _, episode in runs)  # the test below needs collisions to mark
    return runs, env_cfg


@pytest.mark.parametrize("mode", ["pass", "block"])
def test_the_recorded_collisions_follow_the_applied_move_under_drift(mode):
    """With env.actuation_error the field may apply another move than the one commanded, and drift moves particles
    after it: the per-particle collisions are still the env's own count c(s), step by step."""
    env_cfg = EnvConfig(num_particles=4, obstacles=mode, max_steps=30, actuation_error=0.5, brownian=0.2)
    maps = generate(DataConfig(size=[6, 6, 6], max_obstacles=10, max_obstacle_size=4), env_cfg, seed=5, num_maps=3)
    for i in range(maps.num_maps):
        episode = rollout_trajectory(maps, random_walk(i), i, env_cfg)
        assert episode.hits.sum(1).tolist() == episode.collisions.tolist()


@pytest.mark.parametrize("mode", ["pass", "block"])
def test_the_recorded_collisions_per_particle(mode):
    env_cfg = EnvConfig(num_particles=4, obstacles=mode, max_steps=30)
    maps = generate(DataConfig(size=[6, 6, 6], max_obstacles=10, max_obstacle_size=4), env_cfg, seed=5, num_maps=3)
    for i in range(maps.num_maps):
        episode = rollout_trajectory(maps, random_walk(i), i, env_cfg)
        assert episode.hits.shape == (episode.steps, 4)
        assert episode.hits.sum(1).tolist() == episode.collisions.tolist()
        moved = (episode.positions[1:] != episode.positions[:-1]).any(-1)
        inside = episode.obstacles[tuple(episode.positions[1:].transpose(2, 0, 1))]  # (T, P)
        if mode == "pass":  # standing in an obstacle is the collision (a delivered particle stands on t, free)
            assert (episode.hits == inside).all()
        else:  # the refused move is: the particle stays, never inside
            assert not inside.any() and not (episode.hits & moved).any()


def test_structures_are_the_largest_components_then_the_rest():
    grid = np.zeros((40, 8, 8), dtype=bool)
    for i in range(14):  # 14 separate bars along x, of 14 - i voxels: bar i is the (i + 1)-th largest
        grid[: 14 - i, 2 * (i // 4), 2 * (i % 4)] = True
    labels, names, sizes = viewer.structures(grid)
    assert sizes == [14 - i for i in range(viewer.MAX_STRUCTURES - 1)] + [3 + 2 + 1]  # bars 11, 12, 13 share
    assert names[0] == "structure 1" and names[-1] == "3 smaller ones" and len(names) == viewer.MAX_STRUCTURES
    assert ((labels > 0) == grid).all() and labels[0, 0, 0] == 1 and labels[0, 6, 2] == viewer.MAX_STRUCTURES
    assert viewer.structures(grid[:, :4])[1:] == ([f"structure {i + 1}" for i in range(8)], list(range(14, 6, -1)))
    assert viewer.structures(np.zeros((3, 3, 3), bool))[1:] == ([], [])


def test_the_page_holds_the_episodes_and_nothing_from_outside(small):
    runs, env_cfg = small
    page = viewer.viewer_page(runs, env_cfg, "two walks").html
    data = page_data(page)
    assert len(data["maps"]) == 1 and [p["map"] for p in data["panels"]] == [0, 0]  # one map, stored once
    labels = np.frombuffer(base64.b64decode(data["maps"][0]["labels"]), np.uint8).reshape(8, 8, 8)
    assert ((labels > 0) == runs[0][1].obstacles).all()
    assert sum(s["voxels"] for s in data["maps"][0]["structures"]) == runs[0][1].obstacles.sum()
    for panel, (label, episode) in zip(data["panels"], runs, strict=True):
        assert panel["label"] == label and np.array_equal(panel["positions"], episode.positions)
        assert panel["actions"] == episode.actions.tolist() and panel["hits"] == np.argwhere(episode.hits).tolist()
        assert np.array_equal(np.float32(panel["rewards"]), episode.rewards)  # exact: float32 round trip
    # self-contained: plotly.js is inline, nothing is loaded from a URL
    assert viewer.plotly_version(page[page.index("/**"):])
    assert not re.search(r"<(script|link|img|iframe)[^>]*(src|href)=", page)


def test_the_cli_writes_a_viewer_of_several_controllers(tmp_path, capsys):
    out = tmp_path / "episode.html"
    main(["--controller", "follow_path", "--experiment", "exp1", "--map-index", "1", "--html", str(out),
          "--compare", "corner", "--compare", "oracle", "eval.num_maps=3"])
    assert capsys.readouterr().out.split() == [str(out)]
    panels = page_data(out.read_text())["panels"]
    assert [p["label"] for p in panels] == ["controller follow_path", "controller corner", "controller oracle"]
    assert len({json.dumps(p["positions"][0]) for p in panels}) == 1  # the same start set
    assert [p.name for p in tmp_path.iterdir()] == ["episode.html"]  # and no temporary file


def test_an_unwritable_viewer_file_is_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit) as exit_info:
        main(["--controller", "corner", "--experiment", "exp1", "--html", str(tmp_path / "file" / "x.html"),
              "eval.num_maps=2"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.startswith(f"error: --html {tmp_path / 'file' / 'x.html'}: ")
    assert err.count("\n") == 1 and [p.name for p in tmp_path.iterdir()] == ["file"]


def test_the_readmes_viewer_command_runs(tmp_path, capsys):
    """README.md's command: a shipped model on a Warframe crop beside a baseline, as written but for the file."""
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    command = re.search(r"^python -m swarm_ppo\.plot .*?--html \S+$", readme.replace("\\\n", ""), re.S | re.M).group(0)
    argv = shlex.split(command)[3:]
    argv[-1] = str(tmp_path / "simple.html")
    main(argv)
    assert capsys.readouterr().out.split() == [argv[-1]]
    data = page_data(Path(argv[-1]).read_text())
    assert [p["label"].split(" (")[0] for p in data["panels"]] == ["policy nav_scale", "controller compaction"]
    assert data["maps"][0]["size"] == [25, 52, 25] and data["maps"][0]["structures"][0]["voxels"] == 512


@pytest.mark.parametrize("args, message", [
    (["--html", "episode.txt"], "--html episode.txt: must end in .html"),
    (["--out", "fig.png", "--compare", "oracle"], "--compare oracle: the comparison is drawn in the viewer"),
    (["--html", "episode.html", "--compare", "teleport"], "argument --compare: invalid choice: 'teleport'"),
    (["--html", "episode.html", "--compare", "checkpoint"], "argument --compare: invalid choice: 'checkpoint'"),
    ([], "give --out FILE.png, --html FILE.html or both"),
    (["--html", "episode.html", "--gif"], "--gif writes the animation beside --out"),
    (["--html", "episode.html", "--compare", "compaction", "env.obstacles=block"],
     "eval.controller=compaction stacks the swarm in a corner"),
    (["--html", "episode.html"], "--html episode.html: the viewer draws maps of at most 999 voxels, but this one "
                                 "has 1,000 (10x10x10); crop or down-sample it (data.crop, data.size)"),
])
def test_cli_bad_input_fails_with_one_line(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    if message.startswith("--html episode.html: the viewer"):
        monkeypatch.setattr(viewer, "MAX_VOXELS", 999)
    with pytest.raises(SystemExit) as exit_info:
        main(["--controller", "corner", "--experiment", "exp1", *args, "eval.num_maps=2"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.startswith("error: ") and err.count("\n") == 1 and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_the_page_embeds_plotlys_3d_bundle_where_its_version_matches(monkeypatch, small):
    """The vendored partial bundle is the file vendor/README.md names (sha256), and a page embeds it where its
    plotly.js version is the installed plotly's, else plotly's full bundle (whose version the figure is written for)."""
    import hashlib

    import plotly.offline

    readme = (viewer.PARTIAL_PLOTLY.parent / "README.md").read_text()
    assert hashlib.sha256(viewer.PARTIAL_PLOTLY.read_bytes()).hexdigest() in readme
    partial = viewer.PARTIAL_PLOTLY.read_text()
    assert viewer.plotly_version(partial) in readme and viewer.plotly_version("/**\n* plotly.js v9.8.7\n") == "9.8.7"
    runs, env_cfg = small
    same = f"/**\n* plotly.js v{viewer.plotly_version(partial)}\n*/ full"
    for full, embedded in ((same, partial),
                           ("/**\n* plotly.js v0.0.1\n*/ full", "/**\n* plotly.js v0.0.1\n*/ full")):
        monkeypatch.setattr(plotly.offline, "get_plotlyjs", lambda full=full: full)
        viewer.plotly_bundle.cache_clear()
        page = viewer.viewer_page(runs, env_cfg).html
        assert embedded in page and page.count("plotly.js") >= 1
    viewer.plotly_bundle.cache_clear()


# ---------------------------------------------------------------------------------------------- in a browser
@pytest.fixture(scope="module")
def browser(chromium):
    from playwright import sync_api

    with sync_api.sync_playwright() as playwright:
        instance = browser_tools.launch(playwright, chromium)
        yield instance
        instance.close()


def open_viewer(browser, path):
    """The file loaded offline (figures/browser.py), failing on any page error or request beyond the file."""
    page, requests, refused, errors, seconds = browser_tools.open_viewer(browser, path)
    assert errors == [] and refused == [] and all(url.startswith("file:") for url in requests), (errors, requests)
    return page, requests, seconds


def go_to_step(page, t: int) -> None:
    """Move the page's own time slider to step t, as a drag does (it fires `input`), and wait for the scene."""
    page.eval_on_selector("#step", "(el, t) => { el.value = t; el.dispatchEvent(new Event('input')); }", t)
    page.wait_for_function("t => swarmViewer.step === t", arg=t)


SHOWN = """() => document.getElementById("swarm-viewer-plot").data.filter((d) => d.meta.role === "particles")
    .map((d) => ({panel: d.meta.panel, xyz: Array.from(d.x, (x, i) => [x, d.y[i], d.z[i]]), text: d.text}))"""


def shown_positions(page) -> list[dict]:
    return sorted(page.evaluate(SHOWN), key=lambda d: d["panel"])


def canvas_pixels(page) -> np.ndarray:
    """The pixels of the first panel's WebGL canvas, as the browser drew them (RGB)."""
    canvas = page.locator("#swarm-viewer-plot canvas").first
    return np.asarray(Image.open(BytesIO(canvas.screenshot())).convert("RGB"))


def not_flat(pixels: np.ndarray) -> bool:
    colors, counts = np.unique(pixels.reshape(-1, 3), axis=0, return_counts=True)
    return len(colors) > 50 and counts.max() < 0.98 * counts.sum()


def set_checkbox(page, label: str, on: bool) -> None:
    page.get_by_label(label, exact=True).set_checked(on)


@pytest.mark.browser
def test_the_viewer_renders_offline_and_shows_the_envs_positions(browser, small, tmp_path):
    runs, env_cfg = small
    path = viewer.viewer_page(runs, env_cfg, "two walks").write(tmp_path / "episode.html")
    page, requests, _ = open_viewer(browser, path)  # offline: every request but the file's own is refused
    assert page.locator("#swarm-viewer-plot canvas").count() >= 1
    drawn = canvas_pixels(page)
    assert not_flat(drawn)
    set_checkbox(page, "obstacles", False)  # the obstacles are what the canvas showed
    page.wait_for_function("() => document.getElementById('swarm-viewer-plot').data[0].visible === false")
    page.wait_for_timeout(300)
    assert (canvas_pixels(page) != drawn).any(-1).mean() > 0.01
    set_checkbox(page, "obstacles", True)

    steps = [episode.steps for _, episode in runs]
    page.locator("#step").focus()
    page.keyboard.press("ArrowRight")  # a key on the slider: step 1
    page.wait_for_function("swarmViewer.step === 1")
    for t in [1, 4, min(steps), max(steps)]:
        if t != 1:
            go_to_step(page, t)
        for shown, (_, episode) in zip(shown_positions(page), runs, strict=True):
            s = min(t, episode.steps)  # a finished episode stays at its last positions
            assert shown["xyz"] == episode.positions[s].tolist(), (t, shown["panel"])
            a = int(episode.actions[s - 1])
            assert all(f"step {s}: action {a} (" in text and "reward" in text for text in shown["text"])
        assert page.locator("#step-label").text_content() == f"step {t} / {max(steps)}"

    # the mesh is the exposed faces of the shown voxels: the whole map, then a cut along z, then none at all
    obstacles = runs[0][1].obstacles
    assert page.evaluate("swarmViewer.faces") == [exposed_faces(obstacles)] * 2
    page.eval_on_selector("#cut-hi", "el => { el.value = 2; el.dispatchEvent(new Event('input')); }")
    cut = obstacles.copy()
    cut[:, :, 3:] = False
    page.wait_for_function(f"swarmViewer.faces[0] === {exposed_faces(cut)}")
    for box in page.locator("#toggles label", has_text="voxels").all():
        box.locator("input").uncheck()
    page.wait_for_function("swarmViewer.faces[0] === 0")
    set_checkbox(page, runs[1][0], False)  # one panel hidden: the other fills the width
    page.wait_for_function("() => document.getElementById('swarm-viewer-plot').layout.scene.domain.x[1] === 1")
    page.close()


@pytest.mark.browser
def test_the_scene_is_drawn_at_the_screens_own_resolution(browser, small, tmp_path):
    """The 3D scene's canvas holds one pixel per device pixel: its backing store is its CSS size times the screen's
    device pixel ratio (plotly's default would be twice that on every screen)."""
    runs, env_cfg = small
    path = viewer.viewer_page(runs, env_cfg).write(tmp_path / "episode.html")
    for scale in (1, 2):
        page, _, refused, errors, _ = browser_tools.open_viewer(browser, path, scale=scale)
        assert errors == [] and refused == []
        width, css_width = page.evaluate("() => { const c = document.querySelector('#swarm-viewer-plot canvas');"
                                         " return [c.width, c.clientWidth]; }")
        # clientWidth is rounded to whole CSS pixels, so the backing store may differ by up to `scale` pixels;
        # plotly's default would be twice the product
        assert css_width > 100 and abs(width - css_width * scale) <= scale, (scale, width, css_width)
        page.close()


@pytest.mark.browser
def test_a_40_cubed_episode_of_400_steps_is_small_and_shows_the_envs_positions(browser, tmp_path, capsys):
    env_cfg = EnvConfig(num_particles=10, max_steps=400)
    maps = generate(DataConfig(size=[40, 40, 40], generator="rooms"), env_cfg, seed=0, num_maps=1)
    episode = rollout_trajectory(maps, random_walk(0), 0, env_cfg)
    assert episode.steps == 400 and episode.positions.shape == (401, 10, 3)
    path = viewer.viewer_page([("random walk", episode)], env_cfg).write(tmp_path / "episode.html")
    megabytes = path.stat().st_size / 1e6
    load = os.getloadavg()[0]  # what else runs here
    page, _, seconds = open_viewer(browser, path)
    with capsys.disabled():
        print(f"\n40^3, 10 particles, 400 steps: {megabytes:.2f} MB, loaded in {seconds:.2f} s (load {load:.1f})")
    assert megabytes < 10
    # the load time is printed, not asserted: a timing is a measurement (docs/figures.md), and SwiftShader renders on
    # the CPU, so it depends on what else runs; open_viewer's 60 s wait fails a page that never gets ready
    assert not_flat(canvas_pixels(page))
    for t in (0, 137, 400):
        go_to_step(page, t)
        assert shown_positions(page)[0]["xyz"] == episode.positions[t].tolist()
    page.close()


def test_a_flow_field_is_a_layer_of_cones_of_the_envs_expected_carry():
    """With env.flow_strength the page gets a flow toggle and, per panel, cones at moving voxels whose vectors are
    the env's expected carry per step there (the probability times the offset); without flow neither."""
    env_cfg = EnvConfig(num_particles=2, max_steps=10, flow_strength=0.7, flow_inlet="target")
    maps = generate(DataConfig(size=[8, 8, 8], max_obstacles=16, max_obstacle_size=5), env_cfg, seed=0, num_maps=2)
    episode = rollout_trajectory(maps, random_walk(0), 1, env_cfg)
    page = viewer.viewer_page([("walk", episode)], env_cfg).html
    assert {"role": "flow", "name": "flow"} in page_data(page)["layers"]
    cones = [t for t in page_figure(page)["data"] if t["type"] == "cone"]
    assert len(cones) == 1 and 0 < len(cones[0]["x"]) <= viewer.FLOW_CONES
    for x, y, z, u, v, w in zip(*(cones[0][k] for k in "xyzuvw"), strict=True):
        np.testing.assert_allclose([u, v, w], episode.flow[x, y, z], rtol=1e-6)
        assert np.abs(episode.flow[x, y, z]).sum() > 0
    still = viewer.viewer_page([("walk", rollout_trajectory(maps, random_walk(0), 1, EnvConfig(num_particles=2)))],
                               EnvConfig(num_particles=2)).html
    assert "flow" not in [layer["role"] for layer in page_data(still)["layers"]]
    assert not [t for t in page_figure(still)["data"] if t["type"] == "cone"]


@pytest.mark.browser
def test_the_flow_layer_renders_and_its_toggle_hides_it(browser, tmp_path):
    """A vessel-like drifting episode: the page loads offline with no script error, the cones are drawn (the canvas
    changes when the flow toggle hides them) and the particles still show the env's positions."""
    env_cfg = EnvConfig(num_particles=2, max_steps=10, flow_strength=1.0, brownian=0.2)
    maps = generate(DataConfig(size=[8, 8, 8], max_obstacles=10, max_obstacle_size=3), env_cfg, seed=1, num_maps=2)
    episode = rollout_trajectory(maps, random_walk(2), 0, env_cfg)
    path = viewer.viewer_page([("walk", episode)], env_cfg).write(tmp_path / "flow.html")
    page, _, _ = open_viewer(browser, path)
    set_checkbox(page, "obstacles", False)
    page.wait_for_timeout(300)
    drawn = canvas_pixels(page)
    set_checkbox(page, "flow", False)
    page.wait_for_function("() => document.getElementById('swarm-viewer-plot').data"
                           ".filter((d) => d.meta.role === 'flow').every((d) => d.visible === false)")
    page.wait_for_timeout(300)
    assert (canvas_pixels(page) != drawn).any(-1).mean() > 0.005
    go_to_step(page, episode.steps)
    assert shown_positions(page)[0]["xyz"] == episode.positions[episode.steps].tolist()
    page.close()
