# SPDX-License-Identifier: BSD-3-Clause
"""Run a script with Python packages from PyPI, without touching the system.

`ensure(venv_dir, modules, requirements)` returns when every module imports;
otherwise it creates the venv (python3 -m venv), pip-installs the
requirements into it and re-executes the calling script with the venv's
python (once: a second failure is an error).
"""

import importlib
import os
import subprocess
import sys

_REEXEC_FLAG = "BALLCHAIN_VENV_REEXEC"


def ensure(venv_dir, modules, requirements):
    try:
        for module in modules:
            importlib.import_module(module)
        return
    except ImportError:
        pass
    if os.environ.get(_REEXEC_FLAG):
        sys.exit("%s still not importable inside %s" % (", ".join(modules), venv_dir))
    py = os.path.join(venv_dir, "bin", "python")
    if not os.path.exists(py):
        print("creating venv " + venv_dir, file=sys.stderr)
        subprocess.check_call([sys.executable, "-m", "venv", venv_dir])
    subprocess.check_call([py, "-m", "pip", "install", "--quiet"] + list(requirements))
    env = dict(os.environ)
    env[_REEXEC_FLAG] = "1"
    script = os.path.abspath(sys.argv[0])
    os.execve(py, [py, script] + sys.argv[1:], env)
