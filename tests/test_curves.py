"""The curves figure is drawn from real metrics files, and bad run directories fail clearly."""

import json

import numpy as np
import pytest

from swarm_ppo.figures.curves import comparison_figure, episode_ticks, main, plot_runs, running_mean


def write_run(path, seed):
    path.mkdir()
    rng = np.random.default_rng(seed)
    with open(path / "metrics.jsonl", "w") as fh:
        for i in range(1, 21):
            fh.write(json.dumps({"episodes": 100 * i, "reward_mean": float(rng.normal()), "reached_all_rate": 0.5,
                                 "collision_free_rate": float(rng.uniform()), "collisions": 12.0, "loss_total": 0.1,
                                 "episode_length": 30.0 + seed}) + "\n")


def test_running_mean_by_hand():
    np.testing.assert_allclose(running_mean(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])


def test_episode_ticks_are_short():
    from matplotlib.figure import Figure

    ax = Figure().subplots()
    episode_ticks(ax)
    label = ax.xaxis.get_major_formatter()
    assert [label(v, 0) for v in (0, 500, 2000, 160000, 1500000)] == ["0", "500", "2k", "160k", "1.5M"]


def test_plot_several_seeds(tmp_path):
    write_run(tmp_path / "a", 0)
    write_run(tmp_path / "b", 1)
    out = plot_runs([tmp_path / "a", tmp_path / "b"], tmp_path / "fig.png", "two seeds")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_bad_run_dir(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "nope"), "--out", str(tmp_path / "x.png")])
    assert exit_info.value.code == 2 and "metrics.jsonl: no such file" in capsys.readouterr().err
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metrics.jsonl").write_text('{"episodes": 100}\n{"epi')
    with pytest.raises(ValueError, match="metrics.jsonl:2"):
        plot_runs([tmp_path / "broken"], tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_compare_overlays_each_groups_mean(tmp_path):
    """--compare: each panel has one line per group, the mean over that group's runs, computed here by hand from
    the files; a bad group argument is one line and exit 2."""
    for name, seed in (("a0", 0), ("a1", 1), ("b0", 5)):
        write_run(tmp_path / name, seed)

    def column(run, key):
        return [json.loads(line)[key] for line in (tmp_path / run / "metrics.jsonl").read_text().splitlines()]
    fig = comparison_figure({"A": [tmp_path / "a0", tmp_path / "a1"], "B": [tmp_path / "b0"]})
    free_panel, length_panel = fig.axes[1], fig.axes[2]
    a_free = (np.array(column("a0", "collision_free_rate")) + np.array(column("a1", "collision_free_rate"))) / 2
    np.testing.assert_allclose(free_panel.lines[0].get_ydata(), a_free)
    np.testing.assert_allclose(free_panel.lines[1].get_ydata(), column("b0", "collision_free_rate"))
    np.testing.assert_allclose(length_panel.lines[1].get_ydata(), 35.0)
    assert [t.get_text() for t in free_panel.get_legend().get_texts()] == ["A (2 runs)", "B (1 run)"]
    smoothed = comparison_figure({"A": [tmp_path / "a0", tmp_path / "a1"]}, smooth=3).axes[1].lines[0].get_ydata()
    by_hand = [a_free[max(0, i - 2): i + 1].mean() for i in range(len(a_free))]  # the last 3 blocks, fewer at first
    np.testing.assert_allclose(smoothed, by_hand)
    out = tmp_path / "cmp.png"
    main([str(tmp_path / "a0"), str(tmp_path / "a1"), "--label", "A", "--compare", f"B={tmp_path / 'b0'}",
          "--out", str(out)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for bad in (["--compare", "no-equals-sign"], ["--compare", "B=a,"], ["--smooth", "5"]):
        with pytest.raises(SystemExit) as exit_info:
            main([str(tmp_path / "a0"), *bad, "--out", str(out)])
        assert exit_info.value.code == 2, bad
