"""The package layering and the install profiles (ARCHITECTURE.md, "Packages").

* Process packages (agent, gateway, rcu, sitl) import only the core
  (skynet/), never each other; skynet/ imports no process package.
* Imports sit at the top of a module; an import inside a function is allowed
  only for an optional dependency, behind ``except ImportError``.
* The base install (``pip install .``) carries what a drone runs; the RCU's
  and the simulator's dependencies are extras.
* A real agent process starts, against a real SITL, with the RCU, the SITL,
  the launcher, matplotlib and Pillow made unimportable.
"""

from __future__ import annotations

import ast
import pathlib
import signal
import sys
import tomllib

import pytest

from loopback.toml_writer import toml_text
from rcu.planning.pipeline import plan_mission
from skynet import frames
from skynet.mission import load_mission

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROCESS_PACKAGES = ("agent", "gateway", "rcu", "sitl")
CORE = "skynet"
#: First-party top-level packages; everything else is the standard library or a dependency.
FIRST_PARTY = (*PROCESS_PACKAGES, CORE, "loopback", "view", "bench", "tests")


def _sources(*packages: str) -> list[pathlib.Path]:
    return sorted(p for pkg in packages for p in (ROOT / pkg).rglob("*.py"))


def _imported_modules(tree: ast.AST) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
    return out


@pytest.mark.parametrize("pkg", PROCESS_PACKAGES)
def test_a_process_package_imports_only_the_core(pkg):
    bad = []
    for path in _sources(pkg):
        for line, mod in _imported_modules(ast.parse(path.read_text(), str(path))):
            top = mod.split(".")[0]
            if top in FIRST_PARTY and top not in (pkg, CORE):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


def test_the_core_imports_no_process_package():
    bad = []
    for path in _sources(CORE):
        for line, mod in _imported_modules(ast.parse(path.read_text(), str(path))):
            if mod.split(".")[0] in FIRST_PARTY and mod.split(".")[0] != CORE:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


def _guarded_by_import_error(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.Try):
            for h in node.handlers:
                names = [h.type] if not isinstance(h.type, ast.Tuple) else list(h.type.elts)
                if any(isinstance(n, ast.Name) and n.id in ("ImportError", "ModuleNotFoundError") for n in names):
                    return True
    return False


def test_imports_are_at_the_top_of_each_module():
    bad = []
    for path in _sources(*PROCESS_PACKAGES, CORE, "loopback"):
        tree = ast.parse(path.read_text(), str(path))
        parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            p, in_function = node, False
            while p in parents:
                p = parents[p]
                if isinstance(p, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    in_function = True
                    break
            if in_function and not _guarded_by_import_error(node, parents):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not bad, "imports inside functions (not an optional dependency behind except ImportError):\n" + \
        "\n".join(bad)


def test_source_files_stay_small():
    """About 400 lines a file: a reader can take one in at a sitting (STYLE 12)."""
    big = [f"{p.relative_to(ROOT)}: {n}" for p in _sources(*PROCESS_PACKAGES, CORE, "loopback")
           if (n := len(p.read_text().splitlines())) > 420]
    assert not big, "\n".join(big)


def test_the_base_install_is_what_a_drone_runs():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    base = {d.split(">")[0].split("=")[0].split("<")[0].strip().lower() for d in project["dependencies"]}
    for not_on_a_drone in ("matplotlib", "pillow", "tqdm"):
        assert not_on_a_drone not in base, f"{not_on_a_drone} is in the drone's install"
    extras = project["optional-dependencies"]
    assert {"rcu", "sim", "dev"} <= set(extras)
    joined = " ".join(extras["rcu"]).lower()
    assert "matplotlib" in joined and "pillow" in joined


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_agent_starts_without_rcu_sitl_matplotlib_or_pillow(spawn, free_ports, tmp_path):
    mission = ROOT / "tests" / "data" / "mission-solo.toml"
    plan = plan_mission(load_mission(mission))
    (tmp_path / "plan.json").write_text(plan.to_json())
    sitl_port, agent_port = free_ports(2)
    origin = frames.Origin.from_seq(plan.origin)
    lat, lon, alt = frames.enu_to_geodetic(plan.uav(1).takeoff, origin)
    sitl = spawn(sys.executable, "-m", "skynet", "sitl", "-I", "71", "--port", str(sitl_port),
                 "--ekf-delay", "1", f"--home={lat:.9f},{lon:.9f},{alt:.3f},0")
    sitl.wait_line("sitl", 60)
    cfg = {"uav_id": 1, "site": plan.site, "mission": plan.mission_id, "members": [1],
           "plan_file": str(tmp_path / "plan.json"),
           "autopilot": {"url": f"tcp:127.0.0.1:{sitl_port}"},
           "mesh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{agent_port}"]},
           "photos": {"queue_dir": str(tmp_path / "queue")},
           "log": {"dir": str(tmp_path / "logs")}}
    (tmp_path / "agent.toml").write_text(toml_text(cfg))
    blocked_log = tmp_path / "blocked.txt"
    probe = spawn(sys.executable, "-c", "import matplotlib", env={
        "PYTHONPATH": str(ROOT / "tests" / "_procs" / "drone_only"), "SKYNET_BLOCKED_LOG": str(blocked_log)})
    assert probe.popen.wait(30) != 0 and "matplotlib" in blocked_log.read_text(), "the block is not in force"
    blocked_log.unlink()
    agent = spawn(sys.executable, "-m", "skynet", "agent", "--config", str(tmp_path / "agent.toml"), env={
        "PYTHONPATH": str(ROOT / "tests" / "_procs" / "drone_only"), "SKYNET_BLOCKED_LOG": str(blocked_log)})
    agent.wait_line("agent uav1 ready", 90)
    agent.signal(signal.SIGTERM)
    assert agent.popen.wait(30) == 0, "".join(agent._err[-20:])
    tried = set(blocked_log.read_text().split()) if blocked_log.exists() else set()
    # what the agent may try and do without: `skynet`'s command table probing for the other
    # packages' CLIs (absent here, so their commands are not offered), and Pillow, which only
    # reads a camera pose from EXIF when a camera writes no sidecar file
    assert tried <= {"rcu", "sitl", "loopback", "PIL"}, f"the agent needed {sorted(tried)}"
    assert list((tmp_path / "logs").glob("agent-uav1-*.mcap")), "the agent wrote no log"
