"""`python -m swarm_ppo.bench viewer`: how large one episode's viewer file is and how long it takes to load in a
headless Chromium (issue 46: one 40^3 episode of 10 particles over 400 steps under 10 MB and 3 s). The episode is a
seeded random walk on a generated map (the browser test's); the file is loaded --loads times in one browser, each
in a fresh page, and a load is the time from navigation until the viewer says it is ready (meshes built, step 0
drawn); with --full-bundle the same page with plotly's full bundle is loaded too, alternating, and with
--double-resolution the same page drawing its scene at twice the screen's resolution (plotly's default). SwiftShader
renders WebGL on the CPU, so the time depends on what else runs: the JSON gives the load average
before the first load. Needs the `dev` extra's playwright and a chromium (`apt-get install chromium`, or
$SWARM_CHROMIUM)."""

from __future__ import annotations

import os
import statistics
import tempfile
from pathlib import Path

import torch

from swarm_ppo.core.config import DataConfig, EnvConfig
from swarm_ppo.evaluation.timing import machine
from swarm_ppo.figures import browser, viewer
from swarm_ppo.figures.plot import rollout_trajectory
from swarm_ppo.maps.dataset import generate


def add_arguments(parser) -> None:
    parser.add_argument("--size", type=int, default=40, help="cube side of the map")
    parser.add_argument("--generator", choices=["blobs", "rooms", "tunnels"], default="rooms")
    parser.add_argument("--particles", type=int, default=10)
    parser.add_argument("--steps", type=int, default=400, help="episode length (env.max_steps; the walk runs it all)")
    parser.add_argument("--loads", type=int, default=5, help="timed loads of the file (median)")
    parser.add_argument("--seed", type=int, default=0, help="the map's and the walk's seed")
    parser.add_argument("--full-bundle", action="store_true",
                        help="also load the same page with plotly's full bundle instead of the 3D-only one the viewer "
                             "embeds, alternating with it, side by side")
    parser.add_argument("--double-resolution", action="store_true",
                        help="also load the same page drawing its 3D scene at plotly's default of twice the screen's "
                             "resolution instead of the screen's own, alternating with it")


def random_walk(seed: int):
    generator = torch.Generator().manual_seed(seed)
    return lambda env, obs: torch.randint(0, env.num_actions, (1,), generator=generator)


def bench(args) -> dict:
    if min(args.size, args.particles, args.steps, args.loads) < 1:
        raise ValueError("--size, --particles, --steps and --loads must be >= 1")
    chromium = browser.find_chromium()
    if chromium is None:
        raise ValueError("no chromium on PATH: `apt-get install chromium` (Debian) or set SWARM_CHROMIUM")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise ValueError("the viewer benchmark needs playwright: pip install -e '.[dev]'") from exc
    env_cfg = EnvConfig(num_particles=args.particles, max_steps=args.steps)
    maps = generate(DataConfig(size=[args.size] * 3, generator=args.generator), env_cfg, seed=args.seed, num_maps=1)
    episode = rollout_trajectory(maps, random_walk(args.seed), 0, env_cfg)
    page = viewer.viewer_page([("random walk", episode)], env_cfg).html
    pages = {"viewer": page}
    if args.full_bundle:
        from plotly.offline import get_plotlyjs

        pages["full_bundle"] = page.replace(viewer.plotly_bundle(), get_plotlyjs(), 1)
    if args.double_resolution:
        pages["double_resolution"] = page.replace(viewer.PIXEL_RATIO_OPTION, "plotGlPixelRatio: 2", 1)
        if pages["double_resolution"] == page:
            raise ValueError(f"the viewer page has no {viewer.PIXEL_RATIO_OPTION!r} to replace")
    with tempfile.TemporaryDirectory() as tmp:
        paths = {name: Path(tmp) / f"{name}.html" for name in pages}
        for name, path in paths.items():
            path.write_text(pages[name])
        load_average = os.getloadavg()[0]
        seconds, errors = {name: [] for name in pages}, []
        with sync_playwright() as playwright:
            instance = browser.launch(playwright, chromium)
            for _ in range(args.loads):
                for name, path in paths.items():  # alternating: the machine's drift meets both alike
                    opened, _, refused, page_errors, took = browser.open_viewer(instance, path)
                    seconds[name].append(took)
                    errors += page_errors + [f"refused {url}" for url in refused]
                    opened.close()
            instance.close()
        sizes = {name: round(path.stat().st_size / 1e6, 3) for name, path in paths.items()}
    if errors:
        raise ValueError(f"the viewer page failed to load cleanly: {errors[0]}")
    out = {"benchmark": "viewer", "machine": machine(), "chromium": chromium, "map": f"{args.size}^3 {args.generator}",
           "particles": args.particles, "steps": episode.steps,
           "plotly_js": viewer.plotly_version(viewer.plotly_bundle()),
           "file_mb": sizes["viewer"], "load_seconds": [round(s, 3) for s in seconds["viewer"]],
           "load_median_s": round(statistics.median(seconds["viewer"]), 3),
           "load_average_before": round(load_average, 2)}
    for variant in [name for name in pages if name != "viewer"]:  # in the order they were loaded: stable JSON
        out[variant] = {"file_mb": sizes[variant], "load_seconds": [round(s, 3) for s in seconds[variant]],
                        "load_median_s": round(statistics.median(seconds[variant]), 3)}
    return out
