"""experiments/counterfactual.py's counts on a constructed trace, counted by hand; the ablations' switches;
its refusal of a test config. (No end-to-end run: the script's program compiles for minutes on a CPU.)"""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import counterfactual as cf  # noqa: E402

from omninav_jax.agent import policy  # noqa: E402
from omninav_jax.agent.params import AgentParams  # noqa: E402

E, A = policy.EXPLORE, policy.APPROACH
ROOT = Path(__file__).resolve().parents[1]


def _trace():
    """8 steps, views (OmniNav, ablation 0, ablation 1), 3 regions (the last invalid). Step 7 is after the
    episode ended, step 4 approaches (neither counted); step 0 has no frontier (exhausted)."""
    T = 8
    live = np.array([1, 1, 1, 1, 1, 1, 1, 0], bool)
    mode = np.array([E, E, E, E, A, E, E, E])
    exhausted = np.array([1, 0, 0, 0, 0, 0, 0, 0], bool)
    own = np.array([[-1, -1], [10, 10], [10, 10], [10, 10], [10, 10], [20, 20], [20, 20], [5, 5]])
    cell = np.repeat(own[:, None], 3, 1)
    cell[1, 1] = [13, 14]                   # ablation 0 re-decides elsewhere at step 1 (5 cells = 0.5 m)
    cell[4, 1] = [1, 1]                     # approaching: not counted
    cell[7, 1] = [0, 0]                     # after the end: not counted
    cell[6, 2] = [23, 24]                   # ablation 1 differs at step 6 (not a re-decision), 0.5 m
    arg = cell.copy()
    arg[2, 0] = arg[2, 2] = [11, 11]        # OmniNav's argmax moved while its goal was kept (and ablation 1's)
    arg[2, 1] = [12, 12]
    arg[5, 1] = [20, 21]
    arg[6, 2] = own[6]                      # ablation 1's argmax is OmniNav's
    region = np.zeros((T, 3), int)
    region[1] = [2, 1, 2]                   # ablation 0's step-1 goal is in another region
    age = np.repeat(np.array([0, 0, 1, 2, 0, 0, 1, 0], float)[:, None], 3, 1)
    age[6, 2] = 0.0                         # a goal-age mismatch (ablation 1, step 6)
    post = np.tile(np.array([0.5, 0.5, 0.9]), (T, 3, 1))
    post[:, 1] = [0.75, 0.25, 0.1]          # TV 0.25 over the valid regions at every step
    post[3, 2] = [0.2, 0.2, 0.9]            # moved, same normalised posterior: TV 0
    post[0, 2] = [0.0, 0.0, 0.3]            # no mass on the valid regions: TV skipped (moved)
    valid = np.tile(np.array([True, True, False]), (T, 1))
    goal = own.copy()
    goal[4] = [30, 30]                      # approaching a candidate: OmniNav does not drive to its frontier
    base = np.cumsum(np.ones((T, 3)), 0)
    placed = np.array([0, 1, 2, 3, 3, 4, 4, 9])
    groups = np.array([0, 1, 2, 2, 3, 3, 4, 1])
    return dict(live=live, mode=mode, exhausted=exhausted, goal=goal, base=base, end_mode=mode.copy(), cell=cell,
                arg=arg, region=region, goal_age=age, post=post, valid=valid, placed=placed, groups=groups)


def test_compare_counts_a_constructed_trace():
    tr = _trace()
    a = cf.compare(tr, 0, cell_size=0.1)
    assert a["explore"] == 6                   # steps 0, 1, 2, 3, 5, 6
    assert a["redo"] == 2                      # steps 1 and 5 (goal_age 0 with a frontier; step 0 exhausted)
    assert (a["diff"], a["diff_redo"]) == (1, 1)
    assert (a["argdiff"], a["argdiff_redo"]) == (3, 2)        # steps 1, 2, 5
    np.testing.assert_allclose(a["dist"], [0.5])
    assert a["other_region"] == 1 and a["age_mismatch"] == 0
    np.testing.assert_allclose(a["tv"], [0.25] * 6)
    assert a["moved"] == 6
    assert (a["first"], a["first_arg"]) == (1, 1)

    b = cf.compare(tr, 1, cell_size=0.1)
    assert (b["diff"], b["diff_redo"], b["argdiff"], b["argdiff_redo"]) == (1, 0, 0, 0)
    np.testing.assert_allclose(b["dist"], [0.5])
    assert b["other_region"] == 0 and b["age_mismatch"] == 1
    np.testing.assert_allclose(b["tv"], [0.0] * 5)            # step 0 skipped
    assert b["moved"] == 2                                    # steps 0 and 3
    assert (b["first"], b["first_arg"]) == (6, -1)


def test_first_divergence_counts_steps_driven_to_the_frontier():
    tr = _trace()
    tr["cell"][4, 2] = [2, 2]                   # ablation 1 differs while OmniNav approaches ...
    assert cf.compare(tr, 1, 0.1)["first"] == 6  # ... toward its candidate: no divergence there
    tr["goal"][4] = tr["cell"][4, 0]            # approaching with no approach cell: it drives to the frontier
    b = cf.compare(tr, 1, 0.1)
    assert b["first"] == 4 and b["diff"] == 1   # not an EXPLORE step: the EXPLORE counts do not move


def test_agrees_checks_an_ablation_row_against_the_prediction():
    tr = _trace()
    ref = dict(base=tr["base"].copy(), mode=tr["mode"].copy(), goal=tr["goal"].copy())
    ref["base"][2:] += 1.0                      # ablation 0 departs after its first divergence (step 1) ...
    assert not cf.agrees(tr, ref, 0, 0.1)       # ... but its goal there is not the counterfactual's
    ref["goal"][1] = [13, 14]
    assert cf.agrees(tr, ref, 0, 0.1)
    ref["base"][1] += 1.0                       # departs at the divergence step itself: not predicted
    assert not cf.agrees(tr, ref, 0, 0.1)
    same = dict(base=tr["base"], mode=tr["mode"], goal=tr["goal"])
    assert not cf.agrees(tr, same, 1, 0.1)      # ablation 1 diverges at step 6 with goal (23, 24)
    tr["cell"][6, 2] = tr["cell"][6, 0]         # never diverges: its row must be OmniNav's on the live steps
    same["base"] = same["base"].copy()
    same["base"][7] += 1.0                      # step 7 is after the end
    assert cf.agrees(tr, same, 1, 0.1)


def test_groups_and_table():
    tr = _trace()
    assert cf.groups(tr) == dict(steps=6, placed=14, groups=12, alone=4)     # alone: steps 0, 1, 2, 6
    c = {"x": cf.compare(tr, 0, 0.1), "y": cf.compare(tr, 1, 0.1)}
    lines = cf.table([c, c], ["x", "y"]).splitlines()
    x = [s.strip() for s in lines[2].strip("|").split("|")]
    assert x[:8] == ["x", "2", "12", "4", "0.167 (2/12)", "0.500 (2/4)", "0.500 (6/12)", "1.000 (4/4)"]
    assert x[8] == "0.50 / 0.50" and x[9] == "1.000 (2/2)" and x[11] == "0.250 / 0.250 / 0.250"
    y_div = [s.strip() for s in lines[-1].strip("|").split("|")]
    assert y_div == ["y", "2/2", "6.00 / 6.00 / 6.00", "0/2", "-"]
    assert "every instance its own group on 0.667 (8/12) steps" in cf.group_line([cf.groups(tr)] * 2)
    assert cf.age_line([c, c], ["x", "y"]).endswith("x 0, y 2")


def test_tv_distance():
    valid = np.array([True, True, True])
    assert cf.tv_distance(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 2.0]), valid) == pytest.approx(1.0)
    assert cf.tv_distance(np.array([0.2, 0.2, 0.4]), np.array([0.1, 0.1, 0.2]), valid) == pytest.approx(0.0)
    assert np.isnan(cf.tv_distance(np.zeros(3), np.ones(3), valid))


def test_switches_are_the_ablations_search_fields():
    sw = cf.switches(AgentParams(), ["without_dpa", "without_progress"])
    assert sorted(sw) == ["use_dpa", "use_progress"]
    assert sw["use_dpa"].tolist() == [False, True] and sw["use_progress"].tolist() == [True, False]
    with pytest.raises(ValueError, match="outside SearchParams"):
        cf.switches(AgentParams(), ["omninav_star"])


def test_refuses_a_test_config_in_one_line(tmp_path):
    with pytest.raises(ValueError) as e:
        cf.main([str(ROOT / "configs/objectnav.yaml")])
    assert "split test" in str(e.value) and "\n" not in str(e.value)
    (tmp_path / "results.md").write_text("written\n")      # even once its table is written
    with pytest.raises(ValueError, match="split test"):
        cf.main([str(ROOT / "configs/objectnav.yaml"), f"out={tmp_path}"])


def test_compare_confirm_counts_a_constructed_trace():
    """6 steps (the last after the end), views (OmniNav, without_vlm); OmniNav has a candidate from step 1,
    exploits at 2 (approaching from then on, VERIFY at 4), accepts at 4; the ablation picks another best
    at 3 and accepts one step late, and rejects the pursued candidate at 4. Only steps 0-2 are free to
    pursue (the end mode before them is EXPLORE), where the decisions agree: the action first differs at
    step 4 (VERIFY)."""
    E, V = policy.EXPLORE, policy.VERIFY
    live = np.array([1, 1, 1, 1, 1, 0], bool)
    best = np.array([[-1, -1], [3, 3], [3, 3], [3, 5], [3, 3], [3, 3]])
    accept = np.array([[0, 0], [0, 0], [0, 0], [0, 0], [1, 0], [1, 1]], bool)
    exploit = np.array([[0, 0], [0, 0], [1, 1], [0, 0], [0, 1], [0, 0]], bool)
    mode = np.array([E, E, A, A, V, V])
    cand_accepted = np.array([[0, 0], [0, 0], [0, 0], [0, 0], [1, 0], [1, 1]], bool)
    tr = dict(live=live, best=best, accept=accept, exploit=exploit, mode=mode, end_mode=mode.copy(),
              cand_accepted=cand_accepted,
              alpha_best=np.array([0, 0.2, 0.5, 0.6, 0.9, 0.9]), n_obs_best=np.array([0, 1, 3, 4, 11, 11.0]),
              vlm_best=np.array([0, 0, 1, 1, 0, 1], bool))
    c = cf.compare_confirm(tr, 0)
    assert (c["cand"], c["best_diff"], c["accept_diff"], c["exploit_diff"]) == (4, 1, 1, 1)
    assert (c["accept"], c["exploit"], c["decisions"], c["vlm"], c["first"]) == (1, 1, 2, 1, 3)
    assert (c["free"], c["act_go"], c["verify"], c["act_verify"], c["first_act"]) == (3, 0, 1, 1, 4)
    np.testing.assert_array_equal(c["alpha"], [0.5, 0.9])
    np.testing.assert_array_equal(c["n_obs"], [3, 11])
    text = cf.confirm_table([{"without_vlm": c}], ["without_vlm"])
    assert ("| without_vlm | 1 | 4 | 0.250 (1/4) | 1 | 1 | 1 / 1 | 0.700 / 0.540 | 7 | 0.500 (1/2) | 1/1 | 3 "
            "| 3 | 0 | 1 | 1 | 1/1 | 4 |") in text
    tr["exploit"][1] = [0, 1]                  # the ablation would pursue at step 1, a free step
    assert cf.compare_confirm(tr, 0)["act_go"] == 1 and cf.compare_confirm(tr, 0)["first_act"] == 1


def test_agrees_predicts_a_confirmation_departure():
    """The VLM / E-E ablations keep OmniNav's frontier goals and depart where what the agent acts on
    differs (`compare_confirm`'s first_act): their own row must be OmniNav's before that step (base and
    mode) and at it (base), whatever follows; a departure earlier than that is not predicted."""
    tr = _trace()
    tr["cell"][6, 2] = tr["cell"][6, 0]         # ablation 1 never diverges in its frontier goal
    T = len(tr["live"])
    tr.update(best=np.full((T, 3), 3), accept=np.zeros((T, 3), bool), exploit=np.zeros((T, 3), bool),
              cand_accepted=np.zeros((T, 3), bool), alpha_best=np.zeros(T), n_obs_best=np.zeros(T),
              vlm_best=np.zeros(T, bool))
    tr["exploit"][3, 0] = True                  # OmniNav takes up its candidate at step 3, free to; ablation 1 not
    assert cf.departure(tr, 1, 0.1) == (3, "act") and cf.departure(tr, 0, 0.1) == (1, "goal")
    ref = dict(base=tr["base"].copy(), mode=tr["mode"].copy(), goal=tr["goal"].copy())
    ref["mode"][3:] = E                         # after the step it acts otherwise: its mode and poses are its own
    ref["base"][4:] += 1.0
    assert cf.agrees(tr, ref, 1, 0.1)
    ref["base"][3] += 1.0                       # but at the step itself its pose was OmniNav's
    assert not cf.agrees(tr, ref, 1, 0.1)
    ref["base"][3] -= 1.0
    ref["mode"][2] = A                          # and before it, its modes
    assert not cf.agrees(tr, ref, 1, 0.1)
