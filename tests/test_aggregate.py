"""Aggregating seeds: final values and t-intervals against hand computations, alignment of runs of
different lengths, the CLI's table and figure, clear errors for bad metrics files, and refusal of runs
that are not seeds of one configuration."""

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from swarm_ppo.core.config import Config
from swarm_ppo.figures.aggregate import FINAL_METRICS, main, markdown_table, summarize_runs

T_975_2 = 4.302652729911275  # t_{0.975} with 2 degrees of freedom, from a t table
SEEDS = itertools.count()
RESULTS = Path(__file__).resolve().parent.parent / "experiments" / "results"


def write_run(path, blocks, every=100, config=None, **fixed):
    """A run directory: config.yaml (`config`, default: the defaults with a seed of its own) and a
    metrics.jsonl of `blocks` lines; `fixed[key]` lists per-block values of a metric (others 1.0)."""
    path.mkdir()
    (path / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(config or Config(seed=next(SEEDS)))))
    with open(path / "metrics.jsonl", "w") as fh:
        for i in range(blocks):
            row = {"block": i + 1, "episodes": every * (i + 1), **{k: 1.0 for k in FINAL_METRICS}}
            row.update({k: v[i] for k, v in fixed.items()})
            fh.write(json.dumps(row) + "\n")
    return path


def test_final_values_and_t_interval_by_hand(tmp_path):
    # last two blocks: (0.5, 0.7) -> 0.6, (0.8, 1.0) -> 0.9, (0.2, 0.4) -> 0.3; earlier blocks must not count
    runs = [write_run(tmp_path / f"s{i}", 4, reached_all_rate=[9.0, 9.0, a, b])
            for i, (a, b) in enumerate([(0.5, 0.7), (0.8, 1.0), (0.2, 0.4)])]
    m = summarize_runs(runs, last=2)["metrics"]["reached_all_rate"]
    assert m["per_run"] == pytest.approx([0.6, 0.9, 0.3])
    # mean 0.6, sample sd sqrt((0 + 0.09 + 0.09) / 2) = 0.3
    half = T_975_2 * 0.3 / math.sqrt(3)
    assert m["mean"] == pytest.approx(0.6) and m["ci95"] == pytest.approx([0.6 - half, 0.6 + half])


def test_single_run_has_no_interval(tmp_path):
    run = write_run(tmp_path / "only", 5, collisions=[5.0, 4.0, 3.0, 2.0, 1.0])
    summary = summarize_runs([run], last=3)
    assert summary["n"] == 1 and summary["metrics"]["collisions"] == {"mean": 2.0, "ci95": None, "per_run": [2.0]}
    table = markdown_table(summary)
    assert "n=1" in table and "no interval" in table
    assert "| collisions | 2 | – | 1 | 2 |" in table
    assert "episodes 201–500" in table  # blocks 3..5 of 100 episodes


def test_runs_of_different_lengths_align_on_shared_blocks(tmp_path):
    long = write_run(tmp_path / "long", 6, episode_length=[10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
    short = write_run(tmp_path / "short", 4, episode_length=[1.0, 2.0, 3.0, 4.0])
    summary = summarize_runs([long, short], last=2)
    assert summary["blocks"] == 4 and summary["episodes"] == [201, 400]
    assert summary["metrics"]["episode_length"]["per_run"] == [35.0, 3.5]  # blocks 3-4 of each
    assert summarize_runs([long, short], last=50)["last"] == 4  # at most the shared blocks


def test_cli_writes_table_and_figure(tmp_path, capsys):
    runs = [str(write_run(tmp_path / f"s{i}", 12, reward_mean=list(np.linspace(-100, i, 12)))) for i in range(3)]
    md, png = tmp_path / "out" / "table.md", tmp_path / "out" / "fig.png"
    main([*runs, "--last", "4", "--out-md", str(md), "--out-png", str(png)])
    out = capsys.readouterr().out
    assert md.read_text() in out and md.read_text().count("\n| ") == 1 + len(FINAL_METRICS)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 30_000


@pytest.mark.parametrize("content, message", [
    ('{"episodes": 100, "reached_all_rate": 1}\n{"epi', "metrics.jsonl:2: not a JSON line"),
    ("", "metrics.jsonl: no metrics lines yet"),
    ("[1, 2]\n", "metrics.jsonl:1: not a JSON object"),
])
def test_malformed_metrics_fail_with_the_line(tmp_path, capsys, content, message):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.jsonl").write_text(content)
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "run"), "--out-md", str(tmp_path / "t.md")])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.startswith("error: ") and message in err, err
    assert not (tmp_path / "t.md").exists()


def test_missing_key_and_bad_value_name_the_line(tmp_path, capsys):
    write_run(tmp_path / "a", 3)
    lines = (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()
    row = json.loads(lines[1])
    del row["loss_total"]
    (tmp_path / "a" / "metrics.jsonl").write_text("\n".join([lines[0], json.dumps(row), lines[2]]) + "\n")
    with pytest.raises(SystemExit):
        main([str(tmp_path / "a")])
    assert "metrics.jsonl:2: missing loss_total" in capsys.readouterr().err
    write_run(tmp_path / "b", 3, collisions=[1.0, "many", 2.0])
    with pytest.raises(SystemExit):
        main([str(tmp_path / "b")])
    assert "metrics.jsonl:2: not a number: collisions='many'" in capsys.readouterr().err


def test_missing_run_and_mismatched_blocks(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "nope")])
    assert exit_info.value.code == 2 and "metrics.jsonl: no such file" in capsys.readouterr().err
    a, b = write_run(tmp_path / "a", 3, every=100), write_run(tmp_path / "b", 3, every=50)
    with pytest.raises(SystemExit):
        main([str(a), str(b)])
    assert "b/metrics.jsonl:1: logged at episode 50" in capsys.readouterr().err


def test_runs_of_other_configurations_or_twice_are_refused(tmp_path, capsys):
    base = write_run(tmp_path / "base", 3)
    # seeds, logging, the data set file generate writes, the length of the run: still one configuration
    same = Config(seed=7)
    same.data.seed, same.data.out, same.logger.progress, same.ppo.total_episodes = 3, "elsewhere.npz", False, 10
    same.ppo.init_policy = "imitated_seed7/policy.pt"  # a fine-tune's seed starts from its own seed's clone
    assert summarize_runs([base, write_run(tmp_path / "same", 3, config=same)])["n"] == 2
    other = Config(seed=8)
    other.model.value_head, other.ppo.learning_rate = "linear", 1e-3
    (tmp_path / "link").symlink_to(base)
    for runs, needle in [([base, write_run(tmp_path / "other", 3, config=other)],
                          "other: its config differs from"),
                         ([base, tmp_path / "base"], "base: given twice"),
                         ([base, tmp_path / "link"], "link: given twice")]:
        with pytest.raises(SystemExit) as exit_info:
            main([str(r) for r in runs])
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    with pytest.raises(SystemExit):
        main([str(base), str(tmp_path / "other")])
    err = capsys.readouterr().err
    assert "model.value_head: 'tanh' vs 'linear'" in err and "ppo.learning_rate: 8e-05 vs 0.001" in err
    assert "seed:" not in err  # the seeds differ too, but they may


def test_the_shipped_baseline_and_linear_runs_are_not_seeds_of_one_experiment(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(RESULTS / "exp1_seed0"), str(RESULTS / "exp1_linear_seed0")])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "model.value_head: 'tanh' vs 'linear'" in err, err


def test_repeated_blocks_from_two_writers_are_refused(tmp_path, capsys):
    run = write_run(tmp_path / "run", 2)
    lines = (run / "metrics.jsonl").read_text().splitlines()
    (run / "metrics.jsonl").write_text("\n".join([lines[0], lines[0], lines[1], lines[1]]) + "\n")  # 1, 1, 2, 2
    with pytest.raises(SystemExit):
        main([str(run)])
    assert "metrics.jsonl:2: block 1 where block 2 belongs" in capsys.readouterr().err
