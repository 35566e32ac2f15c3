"""Sweep files: expansion, cell identity, and one-line errors for bad input before anything starts."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness import runstate
from harness import sweep as sweeps
from harness.cli import app

SWEEPS_DIR = Path(__file__).resolve().parent.parent / "sweeps"
TINY = "overrides: {train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: 300}\n"


def write(tmp_path: Path, body: str, name: str = "x.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


def expand_text(tmp_path: Path, body: str) -> list[sweeps.Cell]:
    return sweeps.expand(sweeps.load_sweep(write(tmp_path, body)))


# ---- expansion


def test_grid_is_the_product_of_algorithms_scenarios_axes_and_seeds(tmp_path: Path) -> None:
    cells = expand_text(
        tmp_path,
        """
        name: x
        budget: smoke
        algorithms: [madpo]
        scenarios: [HalfCheetah-6x1, Ant-4x2]
        seeds: 2
        axes: {algo.lam: [0, 0.2], algo.incentive: [cs, kl]}
        """,
    )
    assert len(cells) == 2 * 2 * 2 * 2
    combos = {(c.env, c.seed, c.config.algo.lam, c.config.algo.incentive) for c in cells}
    assert len(combos) == 16
    assert {c.seed for c in cells} == {1, 2}  # a count n means seeds 1..n
    # lam 0 given as an int is the float the config holds, and the cell records what was overridden.
    zero = next(c for c in cells if c.config.algo.lam == 0)
    assert isinstance(zero.config.algo.lam, float)
    assert zero.overrides == {"algo.lam": 0.0, "algo.incentive": zero.config.algo.incentive}


def test_override_precedence_and_per_algorithm_and_per_scenario(tmp_path: Path) -> None:
    cells = expand_text(
        tmp_path,
        """
        name: x
        budget: smoke
        algorithms: [happo, madpo]
        scenarios: [HalfCheetah-6x1, Ant-4x2]
        seeds: [7]
        overrides: {train.ppo_epochs: 3, train.n_envs: 4}
        per_scenario: {Ant-4x2: {train.n_envs: 6}}
        per_algorithm: {madpo: {algo.divergence_samples: 100, train.n_envs: 8}}
        """,
    )
    by = {(c.algo, c.env): c.config for c in cells}
    assert all(cfg.train.ppo_epochs == 3 and cfg.seed == 7 for cfg in by.values())
    assert by["happo", "HalfCheetah-6x1"].train.n_envs == 4
    assert by["happo", "Ant-4x2"].train.n_envs == 6  # per_scenario over overrides
    assert by["madpo", "Ant-4x2"].train.n_envs == 8  # per_algorithm over per_scenario
    assert by["madpo", "HalfCheetah-6x1"].algo.divergence_samples == 100
    assert "divergence_samples" not in by["happo", "HalfCheetah-6x1"].algo


def test_include_and_exclude_filter_on_the_resolved_config(tmp_path: Path) -> None:
    body = """
        name: x
        budget: smoke
        algorithms: [happo, madpo]
        scenarios: [HalfCheetah-6x1, Ant-4x2]
        seeds: 3
        include:
          - {algo: madpo}
          - {algo: happo, env: [Ant-4x2]}
        exclude:
          - {seed: 2}
          - {algo: madpo, algo.lam: 0.5}   # Ant-4x2's Table 2 lambda: matches the default, not an override
        """
    cells = expand_text(tmp_path, body)
    assert {(c.algo, c.env) for c in cells} == {("madpo", "HalfCheetah-6x1"), ("happo", "Ant-4x2")}
    assert {c.seed for c in cells} == {1, 3}


def test_grids_union_with_duplicates_once(tmp_path: Path) -> None:
    cells = expand_text(
        tmp_path,
        """
        name: x
        budget: smoke
        scenarios: [HalfCheetah-6x1]
        seeds: 1
        grids:
          - {name: lam, algorithms: [madpo], axes: {algo.lam: [0.1, 0.2]}}
          - {name: sigma, algorithms: [madpo], axes: {algo.sigma: [1000, 2000]}}
          - {name: reference, algorithms: [happo]}
        """,
    )
    # HalfCheetah-6x1's Table 2 values are lam 0.1 and sigma 1000: that cell is in both grids, kept once.
    assert len(cells) == 4
    assert sorted((c.grid, c.config.algo.get("lam"), c.config.algo.get("sigma")) for c in cells) == sorted(
        [("lam", 0.1, 1000.0), ("lam", 0.2, 1000.0), ("sigma", 0.1, 2000.0), ("reference", None, None)]
    )


def test_cells_run_seed_by_seed_so_a_sweep_cut_short_has_the_same_seeds_of_every_arm(tmp_path: Path) -> None:
    cells = expand_text(
        tmp_path,
        """
        name: x
        budget: smoke
        scenarios: [HalfCheetah-6x1, Ant-4x2]
        seeds: [7, 3]
        grids:
          - {name: a, algorithms: [happo, mappo]}
          - {name: b, algorithms: [madpo]}
        """,
    )
    # All of the first seed's cells first (in the file's order of grids, algorithms and scenarios), then
    # the second seed's: stopping after six cells leaves each arm with seed 7 on both robots.
    arms = [(c.grid, c.algo, c.env) for c in cells[:6]]
    assert [c.seed for c in cells] == [7] * 6 + [3] * 6
    assert arms == [(c.grid, c.algo, c.env) for c in cells[6:]]
    assert arms == [
        ("a", "happo", "HalfCheetah-6x1"),
        ("a", "happo", "Ant-4x2"),
        ("a", "mappo", "HalfCheetah-6x1"),
        ("a", "mappo", "Ant-4x2"),
        ("b", "madpo", "HalfCheetah-6x1"),
        ("b", "madpo", "Ant-4x2"),
    ]


# Expanding the 150- and 250-cell grids composes ~50 Hydra configs each: seconds, so marked slow.
SHIPPED = [
    pytest.param(p, id=p.name, marks=[pytest.mark.slow] if p.stem in ("mujoco_main", "sensitivity") else [])
    for p in sorted(SWEEPS_DIR.glob("*.yaml"))
]


@pytest.mark.parametrize("path", SHIPPED)
def test_shipped_sweeps_expand(path: Path) -> None:
    spec = sweeps.load_sweep(path)
    cells = sweeps.expand(spec)
    assert len({c.cell_id for c in cells}) == len(cells)
    expected = {
        "mujoco_main": 250,
        "walltime": 20,
        "smoke": 8,
        "update_order": 45,
        "ablation_incentive": 60,
        "sensitivity": 150,
    }
    if spec.name in expected:
        assert len(cells) == expected[spec.name]


# ---- identity


def test_cell_id_is_stable_and_follows_the_config(tmp_path: Path) -> None:
    body = "name: x\nbudget: smoke\nalgorithms: [madpo]\nscenarios: [Ant-4x2]\nseeds: [1]\n"
    first = expand_text(tmp_path, body)[0]
    again = expand_text(tmp_path, body)[0]
    assert first.cell_id == again.cell_id
    assert first.cell_id.startswith("madpo_Ant-4x2_s1_")
    # Setting a value to what the config already holds is the same cell; an int for a float too.
    same = expand_text(tmp_path, body + "overrides: {algo.lam: 0.5, algo.sigma: 1000}\n")[0]
    assert same.cell_id == first.cell_id
    changed = expand_text(tmp_path, body + "overrides: {algo.lam: 0.2}\n")[0]
    assert changed.cell_id != first.cell_id
    other_budget = sweeps.expand(sweeps.load_sweep(write(tmp_path, body), budget="short"))[0]
    assert other_budget.cell_id != first.cell_id


def test_cell_id_includes_the_code_version_but_not_the_git_commit(monkeypatch: pytest.MonkeyPatch) -> None:
    base = runstate.cell_id("happo", "Ant-4x2", 1, "seed: 1\n")
    monkeypatch.setattr(runstate, "git_commit", lambda: "0" * 40)
    assert runstate.cell_id("happo", "Ant-4x2", 1, "seed: 1\n") == base
    monkeypatch.setattr(runstate, "code_version", lambda: "99.0")
    assert runstate.cell_id("happo", "Ant-4x2", 1, "seed: 1\n") != base


# ---- bad input: one line naming the file and the key, nothing created

GOOD = {
    "name": "name: x",
    "budget": "budget: smoke",
    "algorithms": "algorithms: [happo]",
    "scenarios": "scenarios: [HalfCheetah-6x1]",
    "seeds": "seeds: 1",
}


def sweep_text(**replace: str | None) -> str:
    lines = {**GOOD, **replace}
    return "\n".join(v for v in lines.values() if v is not None) + "\n"


BAD_INPUTS = [
    ("malformed", "name: x\nalgorithms: [happo\n", "malformed YAML at line"),
    ("duplicate key", sweep_text() + "seeds: 2\n", "duplicate key 'seeds'"),
    ("not a mapping", "- a\n- b\n", "top level: must be a mapping"),
    ("unknown key", sweep_text() + "sedes: 3\n", "sedes: unknown key"),
    ("missing name", sweep_text(name=None), "name: missing"),
    ("bad name", sweep_text(name="name: ../up"), "name: must be a name"),
    ("unknown budget", sweep_text(budget="budget: huge"), "budget: unknown budget 'huge'"),
    (
        "unknown algorithm",
        sweep_text(algorithms="algorithms: [happo, mapo]"),
        "algorithms[1]: unknown algorithm",
    ),
    ("unknown scenario", sweep_text(scenarios="scenarios: [Ant-3x3]"), "scenarios[0]: unknown scenario"),
    ("isaac scenario", sweep_text(scenarios="scenarios: [ShadowHandOver]"), "needs Isaac Gym"),
    ("seeds zero", sweep_text(seeds="seeds: 0"), "seeds: a seed count must be >= 1"),
    ("seeds strings", sweep_text(seeds="seeds: [1, two]"), "seeds[1]: must be an integer"),
    (
        "unknown override key",
        sweep_text() + "overrides: {train.n_env: 4}\n",
        "overrides.train.n_env: no config key",
    ),
    (
        "wrong type",
        sweep_text() + "overrides: {train.n_envs: four}\n",
        "overrides.train.n_envs: must be an integer",
    ),
    ("bool for int", sweep_text() + "overrides: {train.ppo_epochs: true}\n", "must be an integer"),
    ("string for list", sweep_text() + "overrides: {train.hidden: big}\n", "must be a list"),
    (
        "axis key missing for an algorithm",
        sweep_text() + "axes: {algo.lam: [0.1, 0.2]}\n",
        "axes.algo.lam: no config key 'algo.lam' for algo=happo",
    ),
    ("axis not a list", sweep_text() + "axes: {train.gamma: 0.9}\n", "axes.train.gamma: an axis must be"),
    (
        "value out of range",
        sweep_text() + "overrides: {train.gamma: 1.5}\n",
        "overrides.train.gamma: train.gamma",
    ),
    (
        "reserved key",
        sweep_text() + "overrides: {seed: 3}\n",
        "overrides.seed: set through the sweep's 'seeds'",
    ),
    (
        "per_algorithm unknown algorithm",
        sweep_text() + "per_algorithm: {hapo: {train.n_envs: 2}}\n",
        "per_algorithm.hapo: unknown name",
    ),
    (
        "include unknown key",
        sweep_text() + "include: [{algo.lamm: 1}]\n",
        "include[0].algo.lamm: not a config key",
    ),
    ("filters leave nothing", sweep_text() + "exclude: [{algo: happo}]\n", "no cell is left"),
    (
        "bad workers",
        sweep_text() + "executor: {workers: 0}\n",
        "executor.workers: must be a positive integer",
    ),
    (
        "unknown slurm key",
        sweep_text() + "executor: {slurm: {partitio: x}}\n",
        "executor.slurm.partitio: unknown",
    ),
    ("grid unknown key", sweep_text() + "grids: [{algos: [happo]}]\n", "grids[0].algos: unknown key"),
    # inputs that validation and the dry run must refuse in one line (not hang, crash or pass)
    ("negative seed", sweep_text(seeds="seeds: [-5]"), "seeds[0]: a seed must be in [0, 4294967295], got -5"),
    ("20-digit seed", sweep_text(seeds="seeds: [12345678901234567890]"), "seeds[0]: a seed must be in [0, "),
    (
        "a hundred million seeds",
        sweep_text(seeds="seeds: 100000000"),
        "seeds: 100000000 seeds make 100,000,000 cells, more than the limit of 5,000; set max_cells",
    ),
    (
        "axes past the cell limit",
        sweep_text(seeds="seeds: 1000") + "axes: {train.clip: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]}\n",
        "top level: algorithms x scenarios x seeds x axes make 6,000 cells, more than the limit of 5,000",
    ),
    ("bad max_cells", sweep_text() + "max_cells: 0\n", "max_cells: must be an integer >= 1"),
    (
        "300-character name",
        sweep_text(name="name: " + "a" * 300),
        "name: is 300 characters long; at most 100",
    ),
    ("non-UTF-8 bytes", b"name: x\xff\xfe\nbudget: smoke\n", "not UTF-8 text (byte 0xff at offset 7)"),
    (
        "infinite lr",
        sweep_text() + "overrides: {train.actor_lr: .inf}\n",
        "train.actor_lr=inf: must be a finite",
    ),
    ("nan eps", sweep_text() + "overrides: {train.opti_eps: .nan}\n", "train.opti_eps=nan: must be a finite"),
    ("nan huber", sweep_text() + "overrides: {train.huber_delta: .nan}\n", "train.huber_delta=nan: must be"),
    ("negative huber", sweep_text() + "overrides: {train.huber_delta: -1}\n", "train.huber_delta=-1"),
    ("nan flush", sweep_text() + "overrides: {log.flush_seconds: .nan}\n", "log.flush_seconds=nan: must be"),
    ("negative flush", sweep_text() + "overrides: {log.flush_seconds: -1}\n", "log.flush_seconds=-1"),
    ("checkpoint every 0", sweep_text() + "overrides: {log.checkpoint_every: 0}\n", "log.checkpoint_every=0"),
    (
        "no hidden layers",
        sweep_text() + "overrides: {train.hidden: []}\n",
        "train.hidden=[]: must be a non-empty",
    ),
    ("zero-width layer", sweep_text() + "overrides: {train.hidden: [0]}\n", "train.hidden=[0]: must be"),
    (
        "zero threads",
        sweep_text() + "overrides: {torch_threads: 0}\n",
        "torch_threads=0: must be an integer >= 1",
    ),
]


@pytest.mark.parametrize(("case", "text", "expected"), BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS])
def test_bad_input_is_one_line_naming_file_and_key_and_starts_nothing(
    tmp_path: Path, case: str, text: str | bytes, expected: str
) -> None:
    path = tmp_path / "x.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    results = tmp_path / "results"
    result = CliRunner().invoke(app, ["sweep", str(path), "--results-dir", str(results)])
    assert result.exit_code == 2, result.output
    message = result.output.strip()
    assert len(message.splitlines()) == 1, message
    assert message.startswith(f"madpo: error: {path}: "), message
    assert expected in message, message
    assert not results.exists()


def test_bad_cli_arguments(tmp_path: Path) -> None:
    path = write(tmp_path, sweep_text())
    runner = CliRunner()
    missing = runner.invoke(app, ["sweep", str(tmp_path / "nope.yaml")])
    assert missing.exit_code == 2 and "cannot read the sweep file" in missing.output
    budget = runner.invoke(
        app, ["sweep", str(path), "--budget", "huge", "--results-dir", str(tmp_path / "r")]
    )
    assert budget.exit_code == 2 and "--budget: unknown budget 'huge'" in budget.output
    executor = runner.invoke(
        app, ["sweep", str(path), "--executor", "cloud", "--results-dir", str(tmp_path / "r")]
    )
    assert executor.exit_code == 2 and "--executor 'cloud': unknown executor" in executor.output
    detach = runner.invoke(app, ["sweep", str(path), "--detach", "--results-dir", str(tmp_path / "r")])
    assert detach.exit_code == 2 and "cannot detach" in detach.output
    assert not (tmp_path / "r").exists()


def test_dry_run_prints_the_grid_and_writes_nothing(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "name: x\nbudget: smoke\nalgorithms: [madpo]\nscenarios: [Ant-4x2]\nseeds: 2\n"
        "axes: {algo.lam: [0.1, 0.2]}\n" + TINY,
    )
    results = tmp_path / "results"
    result = CliRunner().invoke(app, ["sweep", str(path), "--dry-run", "--results-dir", str(results)])
    assert result.exit_code == 0, result.output
    assert "algo.lam" in result.output  # the varying axis is a column
    assert "4 cells (4 new); a run would start or resume 4" in result.output
    assert not results.exists()


def test_every_seed_gets_the_config_compose_config_makes(tmp_path: Path) -> None:
    from madpo.config import compose_config, to_yaml

    cells = expand_text(
        tmp_path,
        "name: x\nbudget: smoke\nalgorithms: [madpo]\nscenarios: [Walker2d-6x1]\nseeds: [4, 9, 2]\n"
        "overrides: {algo.lam: 0.3, train.hidden: [32, 32]}\n",
    )
    for cell in cells:
        direct = compose_config(
            [
                "algo=madpo",
                "env=Walker2d-6x1",
                "budget=smoke",
                "algo.lam=0.3",
                "train.hidden=[32,32]",
                f"seed={cell.seed}",
            ]
        )
        assert cell.config_yaml == to_yaml(direct)
