"""exo_sim.jit: one source for plain Python and compiled callers, and a cache that cannot
go stale."""
import importlib.util
import math
import os
import random
import re

import pytest

from exo_control.common import Gains
from exo_control.pid import pid_coefficients, pid_reset, pid_update
from exo_control.psmc import psmc_coefficients, psmc_reset, psmc_update
from exo_sim import jit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_module_that_compiles_is_part_of_the_cache_key():
    """A module whose functions are compiled (it uses exo_sim.jit) must be hashed into the
    cache directory, or a change to it could leave stale machine code in use."""
    users = set()
    for pkg in ("exo_sim", "exo_control", "exo_tools"):
        base = os.path.join(ROOT, "src", pkg, pkg)
        for name in os.listdir(base):
            if name.endswith(".py"):
                text = open(os.path.join(base, name), encoding="utf-8").read()
                if re.search(r"\bfrom exo_sim\.jit import\b|\bfrom \.jit import\b", text):
                    users.add(f"{pkg}.{name[:-3]}")
    assert users, "no module compiles anything?"
    assert users <= set(jit.COMPILED_MODULES), sorted(users - set(jit.COMPILED_MODULES))
    for name in jit.COMPILED_MODULES:
        assert importlib.util.find_spec(name) is not None, name


def test_cache_directory_follows_the_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("EXO_NUMBA_CACHE_DIR", str(tmp_path))
    here = jit.cache_dir()
    assert os.path.dirname(here) == str(tmp_path) and re.fullmatch(r"[0-9a-f]{16}", os.path.basename(here))
    assert jit.cache_dir() == here   # stable for unchanged sources


@pytest.mark.parametrize("anti_windup", [False, True])
def test_compiled_control_laws_give_the_plain_python_floats(anti_windup):
    """The controller node runs the laws as Python, the offline loop compiled: bit for bit
    the same outputs and memory over a long random sequence, saturated samples and gaps
    included."""
    rng = random.Random(3)
    g = Gains(60.0, 2.0, 300.0, 0.2, 3.0)
    cases = [(psmc_coefficients(g, 0.0005), psmc_reset, psmc_update),
             (pid_coefficients(g, 0.0005, anti_windup), pid_reset, pid_update)]
    for coef, reset, update in cases:
        c_reset, c_update = jit.compile_plain(reset), jit.compile_plain(update)
        mem, u = reset(coef, 0.1, 0.2, 0.5)
        mem_c, u_c = c_reset(coef, 0.1, 0.2, 0.5)
        assert (mem, u) == (tuple(mem_c), u_c)
        q = qr = 0.0
        saturated = 0
        for k in range(3000):
            q += rng.gauss(0.0, 0.01)
            qr = 0.5 * math.sin(k * 0.01) + (0.3 if k % 700 < 50 else 0.0)
            gap = 1 if k % 97 else 3
            out = update(coef, q, qr, mem, gap)
            out_c = c_update(coef, q, qr, mem, gap)
            assert out[:5] == tuple(out_c[:5]) and out[5] == tuple(out_c[5]), k
            mem = out[5]
            saturated += out[1]
        assert 0 < saturated < 3000
