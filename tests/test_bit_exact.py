"""`bit_exact=True` against highway-env, in a subprocess started with the XLA flag it needs."""

import os
import subprocess
import sys

import pytest

from jaxhighway.numerics import BIT_EXACT_XLA_FLAG

pytestmark = pytest.mark.parity


def _run_checks(*args: str) -> str:
    env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {BIT_EXACT_XLA_FLAG}"}
    script = os.path.join(os.path.dirname(__file__), "bit_exact_checks.py")
    out = subprocess.run(
        [sys.executable, script, *args], env=env, capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")
    return out.stdout


def test_bit_exact_checks_in_fma_free_process():
    # lane kernels, the replay, 2 knife-edges (highway, merge) and one kinematic ego (and
    # vmap); not imported here: bit_exact_checks turns jax_enable_x64 on at import
    assert _run_checks("--quick").count("bit-identical") == 5


@pytest.mark.slow
def test_every_bit_exact_check_in_fma_free_process():
    # lane kernels, the replay, KNIFE_EDGES (12) and KINEMATIC_EGOS (4) (and vmap)
    assert _run_checks().count("bit-identical") == 18
