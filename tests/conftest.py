"""Shared fixtures: keep every ROS process of the test run on this machine, in its own domain, logging to tmp.

* At session start this process's environment gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (unless set),
  ``ROS_LOG_DIR`` in the session's tmp folder, and a ``ROS_DOMAIN_ID`` in 1..232 (or ``SMC_TEST_DOMAINS``)
  derived from the pid (or the xdist run) and dealt out among pytest-xdist workers (so workers never share a
  domain).
  Child processes inherit them.
* :func:`fresh_domain_id` gives a test a domain of its own (the next one after the session's, wrapping in
  1..232), and points this process's environment at it for the test's duration; :func:`module_domain_id` does
  the same for a module.
* Fast DDS shared-memory files left in ``/dev/shm`` by processes that were killed are removed after every test
  that used a fresh domain, and at the end of the session (only files whose owner is dead).
"""

from __future__ import annotations

import contextlib
import io
import itertools
import os
import re
import subprocess
from collections.abc import Iterator
from typing import Any

import pytest


def _domain_range() -> tuple[int, int]:
    """1..232 (every domain Fast DDS's default ports allow: a killed node's participant lingers in its domain until
    its lease ends, so the longer before a domain comes round again the better), or ``SMC_TEST_DOMAINS=LO-HI``
    (within 1..232) so that test runs side by side never share a domain."""
    text = os.environ.get("SMC_TEST_DOMAINS", "")
    match = re.fullmatch(r"(\d+)-(\d+)", text.strip())
    if not match:
        return 1, 232
    lo, hi = int(match.group(1)), int(match.group(2))
    if not 1 <= lo <= hi <= 232:
        raise pytest.UsageError(f"SMC_TEST_DOMAINS={text!r}: want LO-HI within 1-232")
    return lo, hi


DOMAIN_LO, DOMAIN_HI = _domain_range()

# numba's kernel cache inside the checkout (as `make test` sets it): a test run compiles each kernel once, and its
# child processes (nodes, `smc` commands) load it instead of compiling again
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                                      ".venv", "numba_cache"))


def _worker() -> tuple[int, int]:
    """This process's pytest-xdist worker index and the run's worker count ((0, 1) without xdist)."""
    match = re.search(r"(\d+)$", os.environ.get("PYTEST_XDIST_WORKER", ""))
    return (int(match.group(1)) if match else 0), max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))


def _run_base() -> int:
    """Where this run starts in the range: from the pid (without xdist), or from the run's id, which every
    xdist worker of one run shares (so that two runs side by side on the default range rarely meet)."""
    run_id = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    return int(run_id[:8], 16) if run_id else os.getpid() * 7


def domain_for(slot: int, worker: int | None = None, workers: int | None = None) -> int:
    """The domain of ``slot`` (0, 1, 2, ... the session's and then each fresh domain in turn) of one worker: the
    range is dealt out in turn (worker ``k`` of ``n`` gets ``LO + k``, ``LO + k + n``, ...), so that xdist workers
    never share a domain, and each worker's domains come round again as late as its share allows."""
    if worker is None or workers is None:
        worker, workers = _worker()
    per_worker = max(1, (DOMAIN_HI - DOMAIN_LO + 1) // workers)
    return DOMAIN_LO + ((_run_base() + slot) % per_worker) * workers + worker % workers


def session_domain_id() -> int:
    """This process's session domain in DOMAIN_LO..DOMAIN_HI (never 0)."""
    return domain_for(0)


_next_domain = itertools.count(1)


def smc_in_process(*args: str) -> subprocess.CompletedProcess[str]:
    """``smc ARGS`` called in this process (:func:`smc_control.cli.main`), its exit code, stdout and stderr captured
    as a child's would be. For refusals and short offline runs, which a process's start-up (about 1 s of imports)
    would cost more than they do; a test that proves what a real process does (no traceback, a signal, the
    environment) starts one. An exception that ``main`` lets through fails the calling test, as a traceback would."""
    from smc_control.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as done:  # argparse's usage errors
            code = done.code if isinstance(done.code, int) else 2
    return subprocess.CompletedProcess(["smc", *args], code, out.getvalue(), err.getvalue())


@contextlib.contextmanager
def reaped(proc: subprocess.Popen[str]) -> Iterator[subprocess.Popen[str]]:
    """``proc``, killed and reaped on the way out if it still runs (an assert failed before it ended)."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def _clean_shm() -> None:
    try:
        from smc_control.runtime.processes import clean_dead_dds_segments
    except ImportError:
        return
    clean_dead_dds_segments()


@pytest.fixture(scope="session", autouse=True)
def ros_session_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """The session's ROS environment (set in ``os.environ``; children inherit it)."""
    keys = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_LOG_DIR")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if not os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    # the fast tier (make check) runs no ROS process: a domain no participant can join makes one that tries fail
    os.environ["ROS_DOMAIN_ID"] = str(NO_DOMAIN if FAST_TIER else session_domain_id())
    os.environ["ROS_LOG_DIR"] = str(tmp_path_factory.mktemp("ros_log"))
    yield {k: os.environ[k] for k in keys}
    _clean_shm()
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _allocate() -> int:
    return domain_for(next(_next_domain))


@contextlib.contextmanager
def _own_domain(ros_session_env: dict[str, str]) -> Iterator[int]:
    """A newly allocated domain in ``os.environ`` meanwhile; afterwards the session's, and dead shm cleaned."""
    domain = _allocate()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    try:
        yield domain
    finally:
        os.environ["ROS_DOMAIN_ID"] = ros_session_env["ROS_DOMAIN_ID"]
        _clean_shm()


@pytest.fixture
def fresh_domain_id(ros_session_env: dict[str, str]) -> Iterator[int]:
    """A domain of the test's own (set in ``os.environ`` while the test runs)."""
    with _own_domain(ros_session_env) as domain:
        yield domain


@pytest.fixture(scope="module")
def module_domain_id(ros_session_env: dict[str, str]) -> Iterator[int]:
    """A domain shared by the tests of one module (for a module-scoped experiment)."""
    with _own_domain(ros_session_env) as domain:
        yield domain


SHARED_RUN_PARAMS_FILE = ("/**:\n  ros__parameters: {use_sim_time: false, gain_everywhere: 1.0}\n"
                          "/controller:\n  ros__parameters:\n    super_twisting: {k1: 150.0, k2: 9000.0}\n")
SHARED_RUN_K2 = 15000.0
"""``--param controller.super_twisting.k2`` of :func:`shared_smc_run` (the file's 9000 must lose to it)."""


@pytest.fixture(scope="session")
def shared_smc_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One ``smc run`` shared by the tests that each check one thing any such run must do, in their own modules
    (one run instead of three): ``smc run --separate`` of the EGR benchmark with super-twisting on S2,
    named explicitly, 2 s, the bench parameter set (``plant.param_set=bench``: the 12-bit encoder), a user's
    parameters file (:data:`SHARED_RUN_PARAMS_FILE`: a ``/**`` section with a key no node declares, the
    controller's k1 and k2) and ``--param controller.super_twisting.k2`` over the file's k2. Its own domain (given
    with ``--domain-id``; the environment is left as it is). Returns the bag, the run folder, the completed
    process."""
    import sys

    tmp = tmp_path_factory.mktemp("shared_smc_run")
    path = tmp / "p.yaml"
    path.write_text(SHARED_RUN_PARAMS_FILE)
    bag = tmp / "bag"
    cmd = [sys.executable, "-m", "smc_control.cli", "run", "--separate", "--plant", "egr", "--law", "super_twisting",
           "--surface", "s2", "--trajectory", "egr_benchmark", "--duration", "2", "--bag", str(bag),
           "--start-delay", "0.3", "--domain-id", str(_allocate()), "--params-file", str(path),
           "--param", "plant.param_set=bench", "--param", f"controller.super_twisting.k2={SHARED_RUN_K2:g}"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)
    _clean_shm()
    return {"bag": bag, "run_dir": tmp / "bag_run", "done": done}


MAX_STALE_SHARE = 0.10
MAX_LOAD_PER_CORE = 2.0
"""A real-time tracking comparison needs a machine that keeps the loop. It is skipped, saying so, above this share
of steps without a fresh command (3 % composed on a quiet machine here) or this load average per core and per
bench run at once. One bench makes about 1 a core here; two side by side left 5.6 and 6.8 on 2 cores on a quiet
machine (after the lockstep pair before them), and tracked within 3 % of a lone bench. Under a load of 9 on 2
cores, other work's, the real-time RMS came 22 % to 64 % away from lockstep's or the offline simulator's, once
with at most 10 % of steps without a fresh command."""


def skip_unless_real_time(bag: os.PathLike[str] | str, load_after: float, result: str, namespace: str = "/",
                          benches: int = 1) -> None:
    """Skip the calling test when the real-time run recorded in ``bag`` (1-minute load average ``load_after``
    just after it; the bench in ``namespace``; ``benches`` run at once, each adding its own load) was not run in
    real time; ``result`` says what was measured, for the skip message."""
    from smc_control.runtime import results

    share = float(results.diagnostics(bag, namespace)["share_without_fresh_command"][-1, 0])
    cores = os.cpu_count() or 1
    limit = MAX_LOAD_PER_CORE * cores * benches
    if share > MAX_STALE_SHARE or load_after > limit:
        pytest.skip(f"the machine could not keep the real-time loop: {100 * share:.1f} % of steps without a fresh "
                    f"command (limit {100 * MAX_STALE_SHARE:g} %), load {load_after:.1f} on {cores} cores "
                    f"(limit {limit:g}: {MAX_LOAD_PER_CORE:g} a core and bench); {result}")


ROS_FIXTURES = frozenset({"fresh_domain_id", "module_domain_id", "shared_smc_run"})
"""A test that starts ROS processes takes one of these (a domain of its own, or the shared ``smc run``)."""

FAST_TIER = bool(os.environ.get("SMC_FAST_TIER", "").strip())
"""``make check``: only the tests that start no ROS process (marked ``ros`` otherwise), plus ruff and mypy."""

ROS_TIER = os.environ.get("SMC_ROS_TIER", "").strip()
"""The other half of ``make test``: only the tests that start ROS processes. ``parallel`` keeps those of
:data:`NOT_REAL_TIME` (``make test`` runs them on two workers), ``serial`` the others (run one at a time, after),
any other value all of them."""

NOT_REAL_TIME = frozenset({
    "test_bag_format", "test_bag_repair", "test_colcon", "test_controller_change", "test_dds_transport",
    "test_foreign_sources", "test_fuzz", "test_isolation", "test_launch", "test_node_parameter_changes",
    "test_output_limit", "test_param_cmd", "test_param_files", "test_pre_roll", "test_private_apis_ros",
    "test_records", "test_start_gate", "test_supervision", "test_use_sim_time",
})
"""The ROS test modules whose asserts the loop's timing cannot change: signals and clean exits, parameters,
bags read back, lockstep runs (deterministic), the graph's isolation, refusals. They run on two workers. Every
other ROS module (and every new one until it is named here) runs serially: beside other work on 2 cores a
real-time check (a rate, a share of steps without a fresh command, no watchdog trip, a real-time RMS) fails more
often on two workers."""

NO_DOMAIN = 233
"""The fast tier's ROS_DOMAIN_ID: beyond Fast DDS's default port mapping (0 to 232), so a test of the fast tier that
starts a ROS participant after all fails instead of running in a shared domain (it must take a ROS fixture)."""


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ros: starts ROS processes (left out of make check's fast tier)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests that take a ROS fixture are marked ``ros`` (and deselected in the fast tier, ``SMC_FAST_TIER=1``).
    Under pytest-xdist's ``--dist loadgroup`` (``make test``), the tests of a module that share a module-scoped
    experiment (every such fixture takes :func:`module_domain_id`) run on one worker, so the bench starts once;
    the others are dealt out one by one."""
    kept, dropped = [], []
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        if names & ROS_FIXTURES:
            item.add_marker(pytest.mark.ros)
        if "module_domain_id" in names:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
        is_ros = bool(names & ROS_FIXTURES)
        if ROS_TIER in ("parallel", "serial") and is_ros:
            module = item.nodeid.split("::")[0].rsplit("/", 1)[-1].removesuffix(".py")
            is_ros = (module in NOT_REAL_TIME) == (ROS_TIER == "parallel")
        (dropped if (FAST_TIER and is_ros) or (ROS_TIER and not is_ros) else kept).append(item)
    if dropped:
        config.hook.pytest_deselected(items=dropped)
        items[:] = kept
