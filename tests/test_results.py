"""Results as data (issue 19 item 4): an outcome enumeration, statistics that are not static,
results that are pytrees of arrays.

The rules checked, each by a criterion independent of the code that builds the results:

* every failure the runner can raise (each subclass of ``SimulationError``, walked from the
  class hierarchy, and ``Interrupted``) has its own :class:`RunResult` item, and every item but
  ``successful`` is some failure's;
* a failed run (max_steps too small, ``throw=False``) reports ``max_steps_reached`` and the
  message of the exception the same run raises with ``throw=True``;
* every leaf of a Simulation and a Climb is a jax array (no str, float or NumPy leaves);
* the statistics are not static: two runs of the same inputs, whose wall times differ, have
  the same tree structure (a static dict of times made every result's treedef different),
  and the times are leaves.
"""

from __future__ import annotations

import json

import equinox as eqx
import jax
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.integrate import diagnosis
from tether_jax.integrate.chunks import Interrupted
from tether_jax.simulation.batch_result import CASE_CODES, ClimbBatch
from tether_jax.simulation.climb_result import Climb
from tether_jax.simulation.climb_setup import paper_climber
from tether_jax.simulation.climbing import climb
from tether_jax.simulation.free import simulate
from tether_jax.simulation.outcome import RunResult, Stats, result_item, result_name, result_of

HOUR = 3600.0
N = 10

#: The failure classes that name no particular cause (the item of "another reason").
GENERIC = {diagnosis.SimulationError, diagnosis.PhysicsError}


def _subclasses(cls):
    out = {cls}
    for sub in cls.__subclasses__():
        out |= _subclasses(sub)
    return out


def _failures():
    """Every failure class the runner can produce, from the class hierarchy (not from the enum)."""
    import tether_jax.simulation.batch  # noqa: F401  (load every module that may define a failure)
    import tether_jax.simulation.climbing  # noqa: F401

    return _subclasses(diagnosis.SimulationError) | {Interrupted}


def _instance(cls):
    if cls is Interrupted:
        return Interrupted(0, 1, 0)
    # A MaxStepsError names the limit (diagnosis.max_steps_error); one without it is another reason.
    return cls("max_steps = 5 reached at t = 1 s" if issubclass(cls, diagnosis.MaxStepsError) else "failed")


@pytest.fixture(scope="module")
def tether10():
    p = tj.TetherParams(n_segments=N)
    return p, tj.solve_equilibrium(p, 20.0)


def test_every_failure_has_its_own_item():
    names = {}
    for cls in _failures():
        item = result_of(_instance(cls))
        assert isinstance(item, RunResult)
        names[cls] = result_name(item)
        assert names[cls] != "successful", cls
        if cls not in GENERIC:
            assert names[cls] != "solver_failed", f"{cls.__name__} has no item of its own in RunResult"
    specific = [names[c] for c in names if c not in GENERIC]
    assert len(specific) == len(set(specific)), names  # one cause, one item
    # No item that nothing produces: each is a failure's, or success.
    assert set(names.values()) | {result_name(result_of(None))} == set(RunResult._name_to_item)
    # The batch checkpoints (tether_jax.climb_batch/1) store the case code by index: the codes of before keep theirs.
    before = ("successful", "max_steps_reached", "non_finite", "energy_drift", "state_bound", "solver_failed")
    assert CASE_CODES[: len(before)] == before
    with pytest.raises(TypeError, match="not a run failure"):
        result_of(ValueError("x"))


def test_an_item_compares_equal_to_its_name_and_to_itself():
    item = result_of(diagnosis.NonFiniteError("x"))
    assert item == "non_finite" and item != "successful"
    assert bool(item == RunResult.non_finite) and not bool(item == RunResult.successful)
    with pytest.raises(ValueError, match="result = 'nope' is invalid"):
        result_item("nope")
    assert dict(Stats()) == {} and len(Stats.of({"steps": 2})) == 1


def test_a_failed_run_reports_its_item_and_message(tether10):
    p, eq = tether10
    kw = dict(counterweight_offset=1000.0, max_steps=5, chunk_duration=HOUR, progress=False)
    with pytest.raises(diagnosis.MaxStepsError) as raised:
        simulate(p, eq, HOUR, **kw)
    sim = simulate(p, eq, HOUR, throw=False, **kw)
    assert bool(sim.result == RunResult.max_steps_reached) and sim.result_name == "max_steps_reached"
    assert sim.message == str(raised.value) and "max_steps = 5" in sim.message
    assert sim.result != "successful"


def _leaves_are_arrays(tree):
    leaves = jax.tree_util.tree_leaves(tree)
    bad = [type(x).__name__ for x in leaves if not isinstance(x, jax.Array)]
    assert not bad, f"non-array leaves: {bad}"
    # eqx.filter keeps every leaf (all are arrays), and tree_map rebuilds the same structure.
    assert len(jax.tree_util.tree_leaves(eqx.filter(tree, eqx.is_array))) == len(leaves)
    doubled = jax.tree_util.tree_map(lambda x: x * 2, tree)
    assert jax.tree_util.tree_structure(doubled) == jax.tree_util.tree_structure(tree)
    return leaves


def test_a_simulation_is_a_pytree_of_arrays_and_its_stats_are_not_static(tether10):
    p, eq = tether10
    kw = dict(counterweight_offset=100.0, chunk_duration=0.5 * HOUR, saves_per_chunk=4, progress=False)
    a = simulate(p, eq, HOUR, **kw)
    b = simulate(p, eq, HOUR, **kw)
    assert a.result == "successful" and a.message == "" and a.result_name == "successful"
    leaves = _leaves_are_arrays(a)
    # Not static: the times differ between the two runs, the structure does not, and they are leaves.
    assert a.stats["wall_time_s"] != b.stats["wall_time_s"]
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    assert any(x is a.stats.wall_time_s for x in leaves)
    # The mapping reads Python values, as the dict of before.
    assert isinstance(a.stats["steps"], int) and a.stats["steps"] > 0 and a.stats["native"] in (True, False)
    assert a.stats["chunks"] == a.stats["chunks_done"] == 2
    assert json.loads(json.dumps(dict(a.stats))) == dict(a.stats)


@pytest.fixture(scope="module")
def failed_climb(tether10):
    """A climb that stops at once (max_steps = 3), with throw=False."""
    p, eq = tether10
    return climb(
        p, eq, paper_climber(eq, p, speed=1000.0), residual_time=HOUR, t1=2 * HOUR, chunk_duration=HOUR,
        max_steps=3, progress=False, throw=False,
    )  # fmt: skip


def test_a_climb_is_a_pytree_of_arrays_with_its_item(failed_climb):
    c = failed_climb
    assert bool(c.result == RunResult.max_steps_reached) and "max_steps = 3" in c.message
    assert c.final_state is not None
    _leaves_are_arrays(c)
    assert c.stats["steps"] == 0 and c.stats["chunks_done"] == 0  # the failed chunk is not kept


def test_a_climb_round_trips_through_its_file(failed_climb, tmp_path):
    c = failed_climb
    path = tmp_path / "climb.npz"
    c.save(path)
    back = Climb.load(path)
    assert back.result_name == c.result_name and back.message == c.message
    assert dict(back.stats) == dict(c.stats)
    for name in ("ts", "snapshots", "anchor", "vertical", "arrival_times"):
        np.testing.assert_array_equal(np.asarray(getattr(back, name)), np.asarray(getattr(c, name)))
    assert back.track.keys() == c.track.keys()
    _leaves_are_arrays(back)
    # The meta's "result" is the string of before: "successful" or the message.
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
    assert meta["result"] == c.message and meta["format"] == "tether_jax climb/1"
    # A file of before (no result_name) reads its failure as solver_failed, with the message.
    del meta["result_name"]
    legacy = tmp_path / "legacy.npz"
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["meta"] = np.asarray(json.dumps(meta))
    np.savez(legacy, **arrays)
    old = Climb.load(legacy)
    assert old.result == "solver_failed" and old.message == c.message


def test_a_batch_holds_one_item_per_case():
    b, size = 3, 2
    track = {"energy": np.zeros((b, size))}
    batch = ClimbBatch(
        ts=np.zeros(size), track=track, snapshot_ts=np.zeros(1), snapshot_nodes=np.array([0]),
        snapshot_reference=np.zeros((b, 1, 3)), snapshots=np.zeros((b, 1, 1, 3)), anchors=np.zeros((b, 3)),
        verticals=np.zeros((b, 3)), start_times=np.zeros((b, 1)), arrival_times=np.ones((b, 1)),
        end_times=np.ones(b), latitudes_deg=np.zeros(b),
        result=np.array([CASE_CODES.index(n) for n in ("successful", "energy_drift", "successful")]),
        messages=["", "drifted", ""], failed_at=np.array([np.nan, 0.0, np.nan]), steps=np.ones(b, int),
        rejected_steps=np.zeros(b, int),
        stats={"chunks": 1, "wall_time_s": 1.0, "solver": "dopri8", "rtol": 1e-8, "atol": 1.0, "native": False},
    )  # fmt: skip
    assert batch.successful.tolist() == [True, False, True]
    assert batch.status.tolist() == ["successful", "energy_drift", "successful"]
    _leaves_are_arrays(batch)
    case = batch.case(1)
    assert case.result == "energy_drift" and case.message == "drifted"
