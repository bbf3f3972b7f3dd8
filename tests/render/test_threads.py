"""The parallel kernels with more than one thread, whatever threads the test process has (the
test servers and their job processes run at one, tests/service/conftest.py `SERVER_THREADS`): a
child process renders and differentiates with two threads and its output must match the slow
reference renderer."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch

from scar3d_core.render.reference import rasterize_reference
from tests.render.scenes import camera, random_model

CHILD = """
import sys, numba, torch
from scar3d_core.render import rasterize
from tests.render.scenes import camera, random_model
assert numba.get_num_threads() == 2, numba.get_num_threads()
cam = camera(96, 72)
model = random_model(5, n=400, sh_degree=2).requires_grad_()
out = rasterize(model, cam)
loss = (out.color * torch.linspace(0, 1, 3, dtype=out.color.dtype)).sum() + out.alpha.sum()
grads = torch.autograd.grad(loss, list(model.parameters().values()))
torch.save({"color": out.color.detach(), "alpha": out.alpha.detach(), "grads": grads}, sys.argv[1])
"""


def test_two_threads_render_and_differentiate_as_the_reference_does(tmp_path: Path) -> None:
    saved = tmp_path / "two_threads.pt"
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "NUMBA_NUM_THREADS": "2", "OMP_NUM_THREADS": "2", "PYTHONPATH": str(root)}
    done = subprocess.run([sys.executable, "-c", CHILD, str(saved)], env=env, cwd=root,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    got = torch.load(saved)
    cam = camera(96, 72)
    model = random_model(5, n=400, sh_degree=2).requires_grad_()
    ref = rasterize_reference(model, cam)
    assert float(ref["alpha"].detach().max()) > 0.5  # the scene covers the image
    assert (got["color"] - ref["color"]).abs().max().item() < 1e-4
    assert (got["alpha"] - ref["alpha"]).abs().max().item() < 1e-4
    loss = (ref["color"] * torch.linspace(0, 1, 3, dtype=ref["color"].dtype)).sum() + ref["alpha"].sum()
    expected = torch.autograd.grad(loss, list(model.parameters().values()))
    for name, g, e in zip(model.parameters(), got["grads"], expected, strict=True):
        scale = e.abs().max().item()
        assert scale > 0, name
        assert (g - e).abs().max().item() / scale < 1e-3, name
