import pytest

from omninav_jax import overrides
from omninav_jax.eval import config


def _write(tmp_path, text, name="exp.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_defaults_filled_and_name_from_file(tmp_path):
    cfg = config.load(_write(tmp_path, "task: objectnav\n", "my_exp.yaml"))
    assert cfg["name"] == "my_exp" and cfg["out"] == "outputs/my_exp"
    assert cfg["methods"] == ["omninav"] and cfg["levels"] == [1, 2, 3]
    assert cfg["houses"] == {**config.DEFAULTS["houses"], "seed": 0} and cfg["houses"] is not config.DEFAULTS["houses"]
    assert cfg["split"] is None                                    # no split: houses as named, seed 0 by default
    assert cfg["params"] == {"memory": {}, "search": {}, "interact": {}, "agent": {}}
    assert cfg["wandb"] == {"mode": "offline", "project": "omninav-jax", "group": None}
    assert set(cfg) == set(config.DEFAULTS)


def test_file_values_and_overrides(tmp_path):
    p = _write(tmp_path, """
name: sweep
task: pickplace
episodes: 4
houses: {count: 2}
memory: {max_instances: 32, world_origin: [-5.0, -5.0, -0.5]}
params:
  search: {lam: 0.5, use_dpa: false}
  agent: {v_max: 0.4}
agent: {policy: greedy}
levels: [2]
""")
    cfg = config.load(p, ["episodes=8", "params.search.lam=0.3", "methods=[omninav,okrobot_star]",
                          "houses.seed=7", "wandb.group=null", "params.interact.recovery=false"])
    assert cfg["episodes"] == 8 and cfg["methods"] == ["omninav", "okrobot_star"]
    assert cfg["params"]["search"] == {"lam": 0.3, "use_dpa": False}
    assert cfg["params"]["interact"] == {"recovery": False}
    assert cfg["houses"] == {"count": 2, "seed": 7, "min_rooms": 3, "max_rooms": 8}
    assert cfg["memory"]["max_instances"] == 32 and cfg["agent"] == {"policy": "greedy"}
    assert cfg["params"]["agent"] == {"v_max": 0.4} and cfg["levels"] == [2]
    assert cfg["name"] == "sweep" and cfg["out"] == "outputs/sweep"


@pytest.mark.parametrize("text, overrides, msg", [
    ("task: objectnav\nepisods: 3\n", (), r"exp.yaml.*unknown key 'episods'"),
    ("task: objectnav\nhouses: {cnt: 3}\n", (), r"unknown key 'houses.cnt'"),
    ("task: objectnav\nparams: {search: {lamda: 1}}\n", (),
     r"unknown key 'params.search.lamda'.*SearchParams"),
    ("task: objectnav\nmemory: {max_inst: 1}\n", (), r"unknown key 'memory.max_inst'.*MemoryConfig"),
    ("task: objectnav\nparams: {agent: {vmax: 1}}\n", (), r"unknown key 'params.agent.vmax'.*NavParams"),
    ("task: objectnav\nmethods: [omninav, cow]\n", (), r"unknown method\(s\) 'cow' in methods; expected"),
    ("task: objectnav\n", ["params.interact.bogus=1"], r"overrides.*params.interact.bogus"),
    ("task: objectnav\nepisodes: '8'\n", (), r"episodes must be an int > 0, got '8'"),
    ("task: objectnav\nepisodes: 0\n", (), r"episodes must be an int > 0, got 0"),
    ("task: objectnav\nepisodes: true\n", (), r"episodes must be an int > 0, got True"),
    ("task: flying\n", (), r"task must be one of objectnav\|instancenav\|dynamic\|pickplace, got 'flying'"),
    ("episodes: 3\n", (), r"missing required key 'task'"),
    ("task: objectnav\nmethods: omninav\n", (), r"methods must be a non-empty list"),
    ("task: objectnav\nworld: {head: [64]}\n", (), r"world.head must be \[width, height\]"),
    ("task: objectnav\nparams: {search: {use_dpa: 1}}\n", (), r"params.search.use_dpa must be a bool"),
    ("task: objectnav\nparams: {search: {lam: yes}}\n", (), r"params.search.lam must be a number, got True"),
    ("task: objectnav\nmemory: {max_points: 2.5}\n", (), r"memory.max_points must be an int"),
    ("task: objectnav\nmemory: {world_origin: [1, 2]}\n", (), r"memory.world_origin must be a list of 3"),
    ("task: objectnav\nagent: [1]\n", (), r"agent must be a mapping"),
    ("task: objectnav\nlevels: [1]\n", (), r"levels applies to task pickplace only"),
    ("task: pickplace\nlevels: [4]\n", (),
     r"levels must be a non-empty list of distinct ints in \[1, 2, 3\]"),
    ("task: objectnav\nwandb: {mode: cloud}\n", (), r"wandb.mode must be one of offline\|online\|disabled"),
    ("task: objectnav\nhouses: {min_rooms: 5, max_rooms: 4}\n", (), r"min_rooms \(5\) > houses.max_rooms"),
    ("task: objectnav\nprogress: 1\n", (), r"progress must be a bool"),
    ("- task\n", (), r"must be a YAML mapping"),
])
def test_bad_configs_name_key_and_file(tmp_path, text, overrides, msg):
    with pytest.raises(ValueError, match=msg) as e:
        config.load(_write(tmp_path, text), overrides)
    assert "exp.yaml" in str(e.value)


def test_missing_file_and_yaml_syntax_error(tmp_path):
    with pytest.raises(ValueError, match=r"nope.yaml: cannot read config"):
        config.load(tmp_path / "nope.yaml")
    with pytest.raises(ValueError, match=r"exp.yaml: YAML syntax error: expected ',' or '\]'.* at line 2") as e:
        config.load(_write(tmp_path, "task: [objectnav\n"))
    assert "\n" not in str(e.value)                      # one line (PyYAML's own message has several)


def test_sections_and_methods_read_from_source_match_the_imported_ones():
    """The schema reads the dataclasses' fields and the method table with `ast` (no JAX import): the same
    names, and the same checks, as the imported classes give."""
    import dataclasses
    import importlib

    from omninav_jax.agent import methods

    for section, (mod, cls) in config._DATACLASS_SECTIONS.items():
        imported = {f.name: str(f.type) for f in dataclasses.fields(getattr(importlib.import_module(mod), cls))}
        read = config._fields(section)
        assert list(read) == list(imported), section
        assert {k: overrides.field_check(v)[1] for k, v in read.items()} == \
            {k: overrides.field_check(v)[1] for k, v in imported.items()}, section
    assert config.method_names() == tuple(methods.METHODS)


def test_apply_overrides_parses_values_and_rejects_malformed():
    d = config.apply_overrides({"a": {"b": 1}}, ["a.b=2.5", "a.c=[x, 1]", "d.e=null", "f=hello"])
    assert d == {"a": {"b": 2.5, "c": ["x", 1]}, "d": {"e": None}, "f": "hello"}
    src = {"a": {"b": 1}}
    config.apply_overrides(src, ["a.b=3"])
    assert src == {"a": {"b": 1}}  # the input is not modified
    with pytest.raises(ValueError, match="expected key=value"):
        config.apply_overrides({}, ["episodes"])
    with pytest.raises(ValueError, match="a.b is not a mapping"):
        config.apply_overrides({"a": {"b": 1}}, ["a.b.c=1"])
    with pytest.raises(ValueError, match="not valid YAML"):
        config.apply_overrides({}, ["x=[1"])


def test_package_import_is_light():
    import subprocess
    import sys

    code = ("import sys, omninav_jax.eval as e; e.metrics, e.store, e.report, e.config; "
            "print(sorted(m for m in ('jax', 'matplotlib', 'wandb') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_experiments_share_a_compiled_pool_only_when_their_rollouts_agree():
    """Rollout.digest (eval.run's pool key): row data (methods, params, episodes, seed) keeps the key; anything the rollout is
    built from (depth size, memory capacity, steps, houses, caption embeddings) changes it."""
    import copy

    import numpy as np

    from omninav_jax.eval import run as run_mod
    from omninav_jax.sim import perception as per
    from stand_ins import TINY_CONFIG, fake_encode

    captions = per.CaptionTable.build(fake_encode)

    def key(captions=captions, **kw):
        cfg = config.validate(dict(copy.deepcopy(TINY_CONFIG), **kw))
        return run_mod.build(cfg, captions=captions).rollout.digest()

    base = key()
    assert key(methods=["omninav"], episodes=3, seed=9, params={"search": {"lam": 0.1}}) == base
    other = dict(world={"head": [24, 12]}, max_steps=21, houses=dict(TINY_CONFIG["houses"], seed=6),
                 memory=dict(TINY_CONFIG["memory"], max_instances=8))
    for k, v in other.items():
        assert key(**{k: v}) != base, k
    shifted = per.CaptionTable(embedding=np.asarray(captions.embedding)[::-1].copy())
    assert key(captions=shifted) != base


def test_agent_section_sets_agent_and_search_configs():
    from omninav_jax.eval import run as run_mod

    ac = run_mod.agent_config({"memory": {"voxel_size": 0.1}, "agent": {"search": {"sweep_loop": "scan",
                                                                                 "sweep_unroll": 2}}})
    assert (ac.memory.voxel_size, ac.search.sweep_loop, ac.search.sweep_unroll) == (0.1, "scan", 2)
    assert run_mod.agent_config({}).search.sweep_loop == "auto"
    with pytest.raises(ValueError, match=r"agent.search: unknown keys \['loop'\]"):
        run_mod.agent_config({"agent": {"search": {"loop": "scan"}}})
    with pytest.raises(ValueError, match="sweep_loop must be"):
        run_mod.agent_config({"agent": {"search": {"sweep_loop": "rows"}}})
    with pytest.raises(ValueError, match="agent.search must be a mapping"):
        run_mod.agent_config({"agent": {"search": "scan"}})
    with pytest.raises(ValueError, match=r"agent: unknown keys \['bogus'\]"):
        run_mod.agent_config({"agent": {"bogus": 1}})


def test_every_shipped_config_loads_and_builds_its_agent():
    from pathlib import Path

    from omninav_jax.eval import run as run_mod

    files = sorted((Path(__file__).resolve().parents[2] / "configs").glob("*.yaml"))
    assert len(files) >= 6
    for f in files:
        cfg = config.load(f)
        run_mod.agent_config(cfg)
        p = run_mod.base_params(cfg)
        if f.stem == "objectnav_explore3m":
            assert float(p.memory.explore_range) == 3.0


def test_split_sets_the_house_seeds_and_refuses_a_contradiction(tmp_path):
    from omninav_jax.eval import splits

    p = tmp_path / "s.yaml"
    p.write_text("task: objectnav\nsplit: test\nhouses: {count: 4}\n")
    cfg = config.load(p)
    assert cfg["houses"]["seed"] == splits.TEST_SEED and splits.house_seeds(cfg)[-1] == splits.TEST_SEED + 3
    assert config.load(p, ["split=dev"])["houses"]["seed"] == splits.DEV_SEED
    with pytest.raises(ValueError, match=r"houses.seed 7 contradicts split test"):
        config.load(p, ["houses.seed=7"])
    with pytest.raises(ValueError, match=r"split must be one of dev\|test or null"):
        config.load(p, ["split=train"])
    assert config.load(p, ["split=null", "houses.seed=7"])["houses"]["seed"] == 7
    # no test episode is shown before its table exists; afterwards it may be
    cfg["out"] = str(tmp_path / "out")
    with pytest.raises(ValueError, match="allowed only after the table is written"):
        splits.check_may_look(cfg, "viz")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "results.md").write_text("# table\n")
    splits.check_may_look(cfg, "viz")
    splits.check_may_look({**cfg, "split": "dev", "out": str(tmp_path / "none")}, "viz")


def test_check_validates_the_sensor_models_params(monkeypatch):
    import copy

    import jax.numpy as jnp

    from omninav_jax.eval import run as run_mod
    from omninav_jax.sim import perception as per
    from stand_ins import TINY_CONFIG

    cfg = config.validate(copy.deepcopy(TINY_CONFIG))
    assert [n for n, _ in run_mod.check(cfg)] == cfg["methods"]
    monkeypatch.setattr(run_mod, "perception_params", lambda c: per.PerceptionParams(fp_context=jnp.float32(2.0)))
    with pytest.raises(ValueError, match=r"^config: PerceptionParams: fp_context must be in \[0, 1\]$"):
        run_mod.check(cfg)


def test_houses_layout_is_optional_and_kept_only_where_given(tmp_path):
    """houses.layout (OPTIONAL: never filled in, so every earlier config keeps its result-store hash)."""
    from omninav_jax.eval import store
    from omninav_jax.sim import houses

    plain = config.load(_write(tmp_path, "task: objectnav\n"))
    assert "layout" not in plain["houses"]
    lattice = config.load(_write(tmp_path, "task: objectnav\nhouses: {layout: lattice}\n"))
    assert lattice["houses"]["layout"] == "lattice"
    assert store.config_hash(lattice) != store.config_hash(plain)       # stated, so hashed (same houses)
    cfg = config.load(_write(tmp_path, "task: objectnav\nhouses: {layout: corridor, max_rooms: 15}\n"))
    assert cfg["houses"] == {"count": 16, "seed": 0, "min_rooms": 3, "max_rooms": 15, "layout": "corridor"}
    assert set(config.OPTIONAL) == {"houses.layout", "world.head_height"} and config.OPTIONAL["houses.layout"] == houses.LAYOUTS[0]
    assert config._LEAVES["houses.layout"][1] == "one of " + "|".join(houses.LAYOUTS)
    with pytest.raises(ValueError, match=r"exp.yaml.*houses.layout must be one of lattice\|corridor, got 'grid'"):
        config.load(_write(tmp_path, "task: objectnav\nhouses: {layout: grid}\n"))


def test_corridor_houses_need_the_memory_to_cover_their_world_box(tmp_path):
    from omninav_jax.eval import run as run_mod

    text = "task: objectnav\nhouses: {layout: corridor, min_rooms: 8, max_rooms: 15}\n"
    cfg = config.load(_write(tmp_path, text))
    hc = run_mod.house_config(cfg["houses"])
    assert (hc.layout, hc.min_rooms, hc.max_rooms, hc.world_extent) == ("corridor", 8, 15, (30.0, 30.0))
    assert run_mod.house_config(config.load(_write(tmp_path, "task: objectnav\n"))["houses"]) == \
        run_mod.houses.HouseConfig(min_rooms=3, max_rooms=8)
    with pytest.raises(ValueError, match=r"exp.yaml: memory.world_origin / world_extent .* must cover") as e:
        run_mod.check(cfg, where="exp.yaml")
    assert "\n" not in str(e.value) and "memory.world_extent: [30, 30, 3.5]" in str(e.value)
    box = "memory: {world_origin: [-15, -15, -0.5], world_extent: [30, 30, 3.5]}\n"
    run_mod.check(config.load(_write(tmp_path, text + box)))
