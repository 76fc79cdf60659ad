"""Makes a Python process a drone's install: the RCU, the simulator, the
launcher and the RCU's third-party dependencies cannot be imported.

Put this directory first on PYTHONPATH; Python imports ``sitecustomize`` at
start. An import of a blocked module raises ModuleNotFoundError, exactly as
on a board where ``pip install .`` left them out, and is recorded in the file
named by $SKYNET_BLOCKED_LOG so a test can show the block was exercised.
"""

import importlib.abc
import os
import sys

BLOCKED = ("rcu", "sitl", "loopback", "matplotlib", "PIL", "tqdm")


class _Block(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        top = fullname.split(".")[0]
        if top in BLOCKED:
            log = os.environ.get("SKYNET_BLOCKED_LOG")
            if log:
                with open(log, "a") as fh:
                    fh.write(fullname + "\n")
            raise ModuleNotFoundError(f"No module named {fullname!r} (not in a drone's install)", name=fullname)
        return None


sys.meta_path.insert(0, _Block())
