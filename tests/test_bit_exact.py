"""`bit_exact=True` against highway-env, in a subprocess started with the XLA flag it needs."""

import os
import subprocess
import sys

import pytest

from jaxhighway.numerics import BIT_EXACT_XLA_FLAG

pytestmark = pytest.mark.parity


def test_bit_exact_checks_in_fma_free_process():
    env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {BIT_EXACT_XLA_FLAG}"}
    script = os.path.join(os.path.dirname(__file__), "bit_exact_checks.py")
    out = subprocess.run(
        [sys.executable, script], env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")
    # lane kernels, the replay, vmap (3), KNIFE_EDGES (10) and KINEMATIC_EGOS (3); not
    # imported here: bit_exact_checks turns jax_enable_x64 on at import
    assert out.stdout.count("bit-identical") == 16
