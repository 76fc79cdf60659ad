"""`skynet COMMAND` builds only that command's parser, and the table that says where each lives is true.

A flying agent is one `skynet agent` process for hours on a small board: the
parsers of the planner (scipy), the certificates (cryptography) and the mission
generator (numpy) must not be imported into it just to parse its own flags.
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys

from skynet.cli import COMMAND_MODULE, MODULES


def test_the_command_table_names_every_command_where_it_is_registered():
    registered = {}
    for modname in MODULES:
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(modname).register(sub)
        registered |= {name: modname for name in sub.choices}
    assert COMMAND_MODULE == registered


def test_the_agent_command_imports_no_planner_or_certificate_code():
    # what `skynet agent --help` imports, from a fresh interpreter (argparse exits 0 after the help)
    code = ("import sys; from skynet.cli import main\n"
            "try:\n    main(['agent', '--help'])\nexcept SystemExit:\n    pass\n"
            "print('imported:', *sorted(m for m in ('scipy', 'matplotlib', 'cryptography', 'rcu', 'sitl')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[-1] == "imported:", out.stdout


def test_an_unknown_command_still_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "skynet", "fly"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert all(name in out.stderr for name in COMMAND_MODULE), out.stderr


def test_a_flying_agent_loads_only_its_own_backend_and_camera():
    """An agent's memory on a small board: what it imports to fly with pymavlink and the autopilot's
    camera leaves out MAVSDK, the simulated camera's world and renderer (scipy), and the certificate
    library; each is loaded once configured."""
    code = ("import sys\n"
            "from agent import main, service, vehicle, camera_companion\n"
            "from agent.config import Backend\n"
            "heavy = ('scipy', 'cryptography', 'mavsdk', 'skynet.render', 'skynet.world', 'agent.camera_simulated')\n"
            "print('flying:', *sorted(m for m in heavy if m in sys.modules))\n"
            "vehicle.backend_class(Backend.MAVSDK); camera_companion.simulated()\n"
            "print('configured:', *sorted(m for m in heavy if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    flying, configured = out.stdout.splitlines()[-2:]
    assert flying == "flying:", out.stdout
    assert {"mavsdk", "skynet.render", "agent.camera_simulated"} <= set(configured.split()[1:]), out.stdout
