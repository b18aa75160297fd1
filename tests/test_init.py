"""The package's import-time settings (sgpred/__init__.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

PROBE = "import sys, os, sgpred; print(os.environ.get('OMP_WAIT_POLICY'), 'torch' in sys.modules)"


def _probe(policy: str | None) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if policy is not None:
        env["OMP_WAIT_POLICY"] = policy
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    return out.stdout.split()


@pytest.mark.parametrize(
    ("preset", "expected"),
    [(None, "PASSIVE"), ("ACTIVE", "ACTIVE"), ("passive", "passive")],
    ids=["unset-becomes-passive", "user-active-kept", "user-value-kept"],
)
def test_omp_wait_policy_set_before_torch(preset: str | None, expected: str) -> None:
    """Set by ``import sgpred`` (the user's own choice wins), before torch is loaded: OpenMP reads it
    once, when torch loads it, so it must already be in the environment then."""
    policy, torch_loaded = _probe(preset)
    assert policy == expected
    assert torch_loaded == "False"


def test_workers_inherit_the_policy() -> None:
    """A process that sgpred starts (a spawned pool worker, a torchrun rank) sees it in its environment."""
    code = "import sgpred, subprocess, sys; subprocess.run([sys.executable, '-c', \"import os; print(os.environ['OMP_WAIT_POLICY'])\"])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "PASSIVE"
