"""Choosing Mitsuba's variant: ``llvm_ad_rgb`` where it works, ``scalar_rgb`` otherwise.

With an unsuitable libLLVM (15/16 on Debian) the LLVM variant aborts the whole process at
the first render, not at ``set_variant``. So the probe renders a small textured mesh in a
child process; only if that child exits cleanly with the expected pixels is LLVM used.
Debian's ``libLLVM.so.19.1`` is preferred through ``DRJIT_LIBLLVM_PATH`` when present and
the variable is not set already. The answer is cached per process.
"""

from __future__ import annotations

import os
import subprocess
import sys
from functools import cache
from pathlib import Path

LLVM_CANDIDATES = ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", "/usr/lib/aarch64-linux-gnu/libLLVM.so.19.1",
                   "/usr/lib/llvm-19/lib/libLLVM.so.19.1")
PROBE_TIMEOUT_S = 120

_PROBE = r"""
import numpy as np
import mitsuba as mi
mi.set_variant("llvm_ad_rgb")
props = mi.Properties()
props["bsdf"] = mi.load_dict({"type": "twosided", "material": {"type": "diffuse", "reflectance": {
    "type": "bitmap", "bitmap": mi.Bitmap(np.full((4, 4, 3), 200, np.uint8))}}})
m = mi.Mesh("probe", 3, 1, props=props, has_vertex_normals=True, has_vertex_texcoords=True)
p = mi.traverse(m)
p["vertex_positions"] = np.array([-1, -1, 0, 1, -1, 0, 0, 1, 0], np.float32)
p["vertex_normals"] = np.array([0, 0, 1] * 3, np.float32)
p["vertex_texcoords"] = np.array([0, 0, 1, 0, 0.5, 1], np.float32)
p["faces"] = np.array([0, 1, 2], np.uint32)
p.update()
scene = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 3},
    "sky": {"type": "constant"}, "probe": m,
    "cam": {"type": "perspective", "fov": 60, "to_world": mi.ScalarTransform4f().look_at(
        origin=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0]),
        "film": {"type": "hdrfilm", "width": 16, "height": 16}, "sampler": {"type": "independent",
        "sample_count": 4}}})
img = np.array(mi.render(scene, seed=1))
aov = np.array(mi.render(scene, integrator=mi.load_dict({"type": "aov", "aovs": "dd.y:depth"})))
assert np.isfinite(img).all() and img.mean() > 0.05 and aov.max() > 2.5, (img.mean(), aov.max())
print("PROBE-OK")
"""


def llvm_library() -> str | None:
    """The libLLVM that drjit should load: $DRJIT_LIBLLVM_PATH, else Debian's 19.1 if present."""
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env:
        return env
    return next((c for c in LLVM_CANDIDATES if Path(c).is_file()), None)


def prepare_environment() -> None:
    """Point drjit at the preferred libLLVM before Mitsuba is imported (no-op if set)."""
    lib = llvm_library()
    if lib and "DRJIT_LIBLLVM_PATH" not in os.environ:
        os.environ["DRJIT_LIBLLVM_PATH"] = lib


def probe_llvm(timeout_s: float = PROBE_TIMEOUT_S) -> tuple[bool, str]:
    """Render with llvm_ad_rgb in a child process -> (works, one-line reason)."""
    prepare_environment()
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                              timeout=timeout_s, env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return False, f"probe timed out after {timeout_s:.0f} s"
    if proc.returncode == 0 and "PROBE-OK" in proc.stdout:
        return True, f"llvm_ad_rgb probe rendered (libLLVM: {os.environ.get('DRJIT_LIBLLVM_PATH', 'default')})"
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
    return False, f"llvm_ad_rgb probe failed (exit {proc.returncode}: {tail[0][:200]})"


@cache
def choose_variant(requested: str = "auto") -> tuple[str, str]:
    """(variant, reason). ``auto`` probes LLVM; an explicit ``llvm_ad_rgb`` is probed too, so a
    broken LLVM gives an error instead of killing the process."""
    from plantbench.errors import UserError

    if requested == "scalar_rgb":
        return "scalar_rgb", "requested"
    ok, why = probe_llvm()
    if ok:
        return "llvm_ad_rgb", why
    if requested == "llvm_ad_rgb":
        raise UserError(why, fix="install libllvm19 (apt-get install libllvm19) and set DRJIT_LIBLLVM_PATH, "
                                 "or use --variant scalar_rgb")
    return "scalar_rgb", why


def set_variant(variant: str):
    """Import Mitsuba with ``variant`` active and return the module."""
    prepare_environment()
    import mitsuba as mi

    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi
