"""The policy's dense layers on pinned AVX2 kernels: numpy's OpenBLAS (Haswell) and numpy's tanh.

PPO-Lagrangian's update is a few small MLPs (thesis §4.1.3: actor, critic and cost critic) run forward
and backward on 1000-row minibatches. Under torch's pinned kernels (MKL's ``COMPATIBLE`` branch, SSE2,
and a scalar ``tanh``) those GEMMs and activations take most of a training step. MKL's faster branches are
not pinned on AMD CPUs (:mod:`clsafe.numerics`), but OpenBLAS's are: started with
``OPENBLAS_CORETYPE=Haswell`` and one thread, its ``sgemm`` runs the same AVX2 + FMA code on every CPU
that has those flags, Intel or AMD. numpy's float32 ``tanh`` runs its X86_V3 loop (numpy's AVX-512 targets
are off, :mod:`clsafe.numerics`). This module computes ``Linear`` (+ ``Tanh``/``ReLU``) layers with them,
forward and backward by hand (no autograd, whose per-op overhead is large at these sizes: experiments/README.md),
and writes the gradients into the parameters' ``.grad``, so torch's optimiser, clipping and state dicts are used
as they are.

* :func:`mlp_layers` -- an ``nn.Sequential`` (nested ones too) as ``(linear, activation)`` pairs.
* :class:`DenseStack` -- the layers with numpy views of their weights; ``numpy`` runs them on an array
  (the rollout's forwards).
* :func:`train_forward`, :func:`train_backward`, :func:`set_grads` -- the forward that keeps each layer's
  input, the hand-written backpropagation, and the gradients written into ``.grad`` (PPO-Lagrangian's
  update, without autograd).
* :func:`gemm` -- one float32 matrix product on a private OpenBLAS instance (Haswell core, one thread: the
  bits of OpenBLAS's GEMM depend on its thread count).
* :func:`ensure_ready` -- loads that instance, and warns when numpy's loops are not the pinned ones.
"""

from __future__ import annotations

import ctypes
import glob
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterable

import numpy as np
import torch as th
from torch import nn

__all__ = ["CORE", "DenseStack", "mlp_layers", "gemm", "ensure_ready", "openblas_core",
           "supported", "train_forward", "train_backward", "set_grads"]

_ACTIVATIONS = {nn.Tanh: "tanh", nn.ReLU: "relu"}
#: The OpenBLAS core whose kernels the GEMMs run: AVX2 + FMA, the same code on every CPU with those flags.
CORE = "Haswell"
_ROW_MAJOR, _NO_TRANS, _TRANS = 101, 111, 112
_lib: ctypes.CDLL | None = None
_warned = False


def _numpy_openblas_path() -> str | None:
    libs = os.path.join(os.path.dirname(os.path.dirname(np.__file__)), "numpy.libs")
    found = sorted(glob.glob(os.path.join(libs, "libscipy_openblas64_*.so")))
    return found[0] if found else None


def _private_openblas() -> ctypes.CDLL:
    """A private copy of numpy's OpenBLAS, started with ``OPENBLAS_CORETYPE=Haswell`` and one thread.

    OpenBLAS picks its kernels once, when it is loaded, and numpy's copy is loaded with numpy: a copy of
    the library file loaded under another name is a second, independent instance, so the pinned kernels
    do not depend on when numpy was imported, and numpy's own BLAS (the rest of the pipeline) is left as
    it is. The file is removed once loaded.
    """
    global _lib
    if _lib is not None:
        return _lib
    src = _numpy_openblas_path()
    if src is None:
        raise RuntimeError("the avx2 kernel branch needs numpy's bundled OpenBLAS (numpy's PyPI wheel); "
                           "install numpy from requirements.txt or set CLSAFE_KERNELS=compatible")
    fd, copy = tempfile.mkstemp(prefix="clsafe-openblas-", suffix=".so")
    saved = {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS", "OPENBLAS_VERBOSE")}
    try:
        with os.fdopen(fd, "wb") as out, open(src, "rb") as inp:
            shutil.copyfileobj(inp, out)
        os.environ.update(OPENBLAS_CORETYPE=CORE, OPENBLAS_NUM_THREADS="1")
        os.environ.pop("OPENBLAS_VERBOSE", None)
        lib = ctypes.CDLL(copy, mode=ctypes.RTLD_LOCAL)
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        os.unlink(copy)
    lib.scipy_openblas_get_corename64_.restype = ctypes.c_char_p
    lib.scipy_openblas_set_num_threads64_(1)
    core = lib.scipy_openblas_get_corename64_().decode()
    if core != CORE:
        raise RuntimeError(f"OpenBLAS started with OPENBLAS_CORETYPE={CORE} runs its {core} kernels: this CPU "
                           "cannot run the avx2 kernel branch; set CLSAFE_KERNELS=compatible")
    f = lib.scipy_cblas_sgemm64_
    f.restype = None
    i64, fl, ptr = ctypes.c_int64, ctypes.c_float, ctypes.c_void_p
    f.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, i64, i64, i64, fl, ptr, i64, ptr, i64, fl, ptr, i64]
    _lib = lib
    return lib


def openblas_core() -> str:
    """The core type of the kernels' private OpenBLAS (``"Haswell"``); loads it on first use."""
    return _private_openblas().scipy_openblas_get_corename64_().decode()


def ensure_ready() -> None:
    """Load the pinned GEMM (:func:`_private_openblas`) and warn when numpy runs AVX-512 loops.

    numpy's ``tanh`` loops are pinned to X86_V3 by ``NPY_DISABLE_CPU_FEATURES``, which numpy reads when it
    is imported: a numpy imported before clsafe runs its AVX-512 loops on an AVX-512 CPU.

    Raises:
        RuntimeError: when numpy has no bundled OpenBLAS, or it cannot run the Haswell kernels.
    """
    global _warned
    _private_openblas()
    if not _warned:
        from numpy._core import _multiarray_umath as umath

        if umath.__cpu_features__.get("X86_V4"):
            _warned = True
            warnings.warn("numpy runs its AVX-512 loops (it was imported before clsafe pinned them): the training "
                          "kernels' tanh then depends on this CPU. Import clsafe before numpy", RuntimeWarning,
                          stacklevel=2)


def gemm(a: np.ndarray, b: np.ndarray, trans_a: bool = False, trans_b: bool = False,
         b_ptr: int | None = None) -> np.ndarray:
    """``op(a) @ op(b)`` in float32 on the pinned kernels.

    Args:
        a, b: float32 matrices (made C-contiguous if they are not).
        trans_a, trans_b: use the transpose of ``a`` / ``b``.
        b_ptr: ``b``'s data pointer, when the caller keeps it (a layer's weights).
    """
    lib = _lib or _private_openblas()
    if a.dtype != np.float32 or not a.flags.c_contiguous:
        a = np.ascontiguousarray(a, dtype=np.float32)
    if b_ptr is None and (b.dtype != np.float32 or not b.flags.c_contiguous):
        b = np.ascontiguousarray(b, dtype=np.float32)
    m, k = (a.shape[1], a.shape[0]) if trans_a else a.shape
    k2, n = (b.shape[1], b.shape[0]) if trans_b else b.shape
    if k != k2:
        raise ValueError(f"gemm: inner dimensions differ ({k} and {k2})")
    c = np.empty((m, n), dtype=np.float32)
    if m and n:
        lib.scipy_cblas_sgemm64_(_ROW_MAJOR, _TRANS if trans_a else _NO_TRANS, _TRANS if trans_b else _NO_TRANS,
                                 m, n, k, 1.0, a.ctypes.data, a.shape[1], b.ctypes.data if b_ptr is None else b_ptr,
                                 b.shape[1], 0.0, c.ctypes.data, n)
    return c


def mlp_layers(*modules: nn.Module) -> list[tuple[nn.Linear, str | None]]:
    """``modules`` (``nn.Sequential``s, nested or not, and ``nn.Linear``s) as ``(linear, activation)`` pairs.

    Raises:
        TypeError: for a layer other than ``nn.Linear``, ``nn.Tanh``, ``nn.ReLU`` (or an activation first).
    """
    out: list[tuple[nn.Linear, str | None]] = []

    def walk(mods: Iterable[nn.Module]) -> None:
        for m in mods:
            if isinstance(m, nn.Sequential):
                walk(m)
            elif isinstance(m, nn.Linear):
                out.append((m, None))
            elif type(m) in _ACTIVATIONS and out and out[-1][1] is None:
                out[-1] = (out[-1][0], _ACTIVATIONS[type(m)])
            else:
                raise TypeError(f"clsafe.agents.kernels computes Linear, Tanh and ReLU layers, not {type(m).__name__}")

    walk(modules)
    return out


def supported(*modules: nn.Module) -> bool:
    """True when :func:`mlp_layers` can compute ``modules``."""
    try:
        mlp_layers(*modules)
    except TypeError:
        return False
    return True


def _activate(z: np.ndarray, act: str | None) -> np.ndarray:
    if act == "tanh":
        np.tanh(z, out=z)
    elif act == "relu":
        np.maximum(z, 0.0, out=z)
    return z


class DenseStack:
    """Dense layers (:func:`mlp_layers`) with numpy views of their weights, for the pinned kernels.

    The views share memory with the parameters, so they follow every in-place update (Adam's, a
    ``load_state_dict``); rebuild the stack when the parameters themselves are replaced
    (:meth:`is_current`).

    Args:
        layers: ``(linear, activation)`` pairs, as :func:`mlp_layers` gives them.
    """

    def __init__(self, layers: list[tuple[nn.Linear, str | None]]):
        self.layers = [(lin, lin.weight.detach().numpy(), lin.bias.detach().numpy(), act) for lin, act in layers]
        self._ptrs = self._pointers()

    def _pointers(self) -> tuple[int, ...]:
        return tuple(p.data_ptr() for lin, *_ in self.layers for p in (lin.weight, lin.bias))

    def is_current(self) -> bool:
        """True while every parameter still lives where the views point."""
        return self._pointers() == self._ptrs

    def numpy(self, x: np.ndarray) -> np.ndarray:
        """The layers on ``x`` (``(batch, in)``), as numpy (the rollout's forward: :func:`train_forward`'s output)."""
        return train_forward(self, x)[0]


def train_forward(stack: DenseStack, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The layers on ``x`` with every layer's input kept for :func:`train_backward` (the last is the output)."""
    h = np.ascontiguousarray(x, dtype=np.float32)
    keep = [h]
    for lin, wn, bn, act in stack.layers:
        z = gemm(h, wn, trans_b=True, b_ptr=lin.weight.data_ptr())
        z += bn
        h = _activate(z, act)
        keep.append(h)
    return h, keep


def train_backward(stack: DenseStack, keep: list[np.ndarray], grad: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Backpropagation of ``grad`` (d loss / d output) through the layers: ``(dW, db)`` per layer, first to last.

    With ``h_i = act(h_{i-1} W_i^T + b_i)``: ``g_i = (g_{i+1} W_{i+1}) * act'(h_i)``, ``dW_i = g_i^T h_{i-1}``,
    ``db_i = sum_rows g_i`` (the chain rule of an MLP; ``act'`` is ``1 - h^2`` for tanh, ``h > 0`` for ReLU).
    """
    out: list[tuple[np.ndarray, np.ndarray]] = []
    g = np.ascontiguousarray(grad, dtype=np.float32)
    for i in range(len(stack.layers) - 1, -1, -1):
        lin, wn, _, act = stack.layers[i]
        y = keep[i + 1]
        if act == "tanh":
            t = np.multiply(y, y)
            np.subtract(1.0, t, out=t)
            g = np.multiply(g, t, out=t)
        elif act == "relu":
            g = g * (y > 0)
        out.append((gemm(g, keep[i], trans_a=True), g.sum(axis=0)))
        if i:
            g = gemm(g, wn, b_ptr=lin.weight.data_ptr())
    return out[::-1]


def set_grads(stack: DenseStack, grads: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Write :func:`train_backward`'s ``(dW, db)`` into the layers' ``.grad`` (replacing what is there)."""
    for (lin, *_), (gw, gb) in zip(stack.layers, grads):
        lin.weight.grad = th.from_numpy(gw)
        lin.bias.grad = th.from_numpy(gb)


