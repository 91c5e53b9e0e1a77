"""Shared helpers: an analytic surface-distance oracle and typical touching actions."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from nbt_envs.world.actions import TouchAction, level_roll
from nbt_envs.world.hand import HandModel, orientation_for


def surface_distance(model, data, geom, point):
    """Unsigned distance (m) from a world point to the surface of a primitive geom.

    Closed forms per geom type, independent of MuJoCo's collision code.
    """
    local = data.geom_xmat[geom].reshape(3, 3).T @ (np.asarray(point) - data.geom_xpos[geom])
    size = model.geom_size[geom]
    t = model.geom_type[geom]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_PLANE:
        return abs(local[2])
    if t == G.mjGEOM_SPHERE:
        return abs(np.linalg.norm(local) - size[0])
    if t == G.mjGEOM_BOX:
        q = np.abs(local) - size[:3]
        outside = np.linalg.norm(np.maximum(q, 0.0))
        inside = min(max(q[0], q[1], q[2]), 0.0)
        return abs(outside + inside)
    if t == G.mjGEOM_CYLINDER:
        q = np.array([np.hypot(local[0], local[1]) - size[0], abs(local[2]) - size[1]])
        return abs(np.linalg.norm(np.maximum(q, 0.0)) + min(max(q[0], q[1]), 0.0))
    if t == G.mjGEOM_CAPSULE:
        z = np.clip(local[2], -size[1], size[1])
        return abs(np.linalg.norm(local - np.array([0.0, 0.0, z])) - size[0])
    raise AssertionError(f"no oracle for geom type {t}")


def poke(name, surface, target, direction, back=0.1, past=0.03, roll=0.0, opening=0.0, T=40):
    """A straight poke whose ``surface`` travels along ``direction`` through ``target``.

    The surface's reference point (palm face centre, inner face of the left
    finger, left fingertip) passes ``target`` at the fraction back / (back + past).
    ``roll="level"`` keeps the palm's long side horizontal.
    """
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    if roll == "level":
        roll = level_roll(surface, d)
    q = orientation_for(surface, d, roll)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    R = R.reshape(3, 3)
    offset = HandModel.shipped().surface_point(surface, opening)
    palm_at_target = np.asarray(target, float) - R @ offset
    return TouchAction.line(name, "poke", surface, palm_at_target - back * d,
                            palm_at_target + past * d, q, opening, T)


def simulated_stops(sim, toucher, action, offsets) -> np.ndarray:
    """MuJoCo's stop step of ``action`` with the object of ``sim`` at each offset (``T``
    where the move ran to its end): the oracle of the belief's first-contact prediction."""
    out = []
    for off in offsets:
        sim.set_object_offset(off)
        r = toucher.execute(action)
        out.append(r.stop_index if r.stopped else action.T)
    return np.array(out)


# --- the reliability record ----------------------------------------------------------------
# ``pytest tests/test_reliability.py tests/test_faults.py --reliability-record PATH.md``
# writes the README's reliability tables from the run itself: every test marked
# ``@pytest.mark.tried(table, what)`` adds the cases it tried (one per test, or what it
# counted with the ``tally`` fixture: a loop's trials, hypothesis's examples) and, if it
# failed, one failure to its row.

import pytest  # noqa: E402

TABLES = {"inputs": ("what", "tried", "failed"),
          "faults": ("fault injected", "trials", "failed (data lost or a half-written "
                                                 "file accepted)")}
_TALLY = pytest.StashKey[list]()
_ROWS = pytest.StashKey[dict]()


def pytest_addoption(parser):
    parser.addoption("--reliability-record", metavar="PATH.md", default=None,
                     help="write the tried/failed tables of the tests marked 'tried' as a "
                          "Markdown record to PATH.md")


def pytest_configure(config):
    config.addinivalue_line("markers", "tried(table, what): a reliability case, counted in "
                                       "the record of --reliability-record")
    config.stash[_ROWS] = {}
    if config.getoption("--reliability-record") and config.option.markexpr == "not slow":
        # The record counts every case, the slow ones too (the default run leaves them out).
        config.option.markexpr = ""


@pytest.fixture
def tally(request):
    """``tally(n=1)``: this test tried ``n`` more cases (its ``tried`` row counts them
    instead of 1)."""
    counts = request.node.stash.setdefault(_TALLY, [0])

    def add(n: int = 1) -> None:
        counts[0] += n
    return add


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    mark = item.get_closest_marker("tried")
    if mark is not None and (report.when == "call" or (report.when == "setup"
                                                         and not report.passed)):
        if report.skipped:
            return report
        table, what = mark.args
        if table not in TABLES:
            raise ValueError(f"tried marker of {item.nodeid}: table {table!r} is not one of "
                             f"{sorted(TABLES)}")
        row = item.config.stash[_ROWS].setdefault((table, what), [0, 0])
        counted = item.stash.get(_TALLY, [0])[0]
        row[0] += counted if counted else 1
        row[1] += int(report.failed)
    return report


def pytest_sessionfinish(session, exitstatus):
    path = session.config.getoption("--reliability-record")
    if not path:
        return
    from baselines import record
    rows = session.config.stash[_ROWS]
    tables = []
    for table, head in TABLES.items():
        body = [[what, tried, failed] for (t, what), (tried, failed) in rows.items()
                if t == table]
        if body:
            tables.append(("", record.markdown(list(head), body)))
    args = " ".join(str(a) for a in session.config.invocation_params.args)
    record.write(path, f"pytest {args}", tables)
