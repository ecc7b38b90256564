"""The Gaussians being optimised: pre-activation parameters, their Adam state, and the edits
densification makes to both (append, keep a subset, overwrite one attribute)."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from baselines.gs.ply import GaussianCloud

SH_C0 = 0.28209479177387814
PARAMS = ("means", "sh_dc", "sh_rest", "opacity", "log_scales", "quats")
"""Parameter names. Shapes: means (N, 3) m; sh_dc (N, 1, 3); sh_rest (N, K-1, 3); opacity (N,)
logit; log_scales (N, 3) log m; quats (N, 4) wxyz raw."""


def rgb_to_sh(rgb: np.ndarray) -> np.ndarray:
    """Colour in [0, 1] -> degree-0 SH coefficient (graphdeco's RGB2SH)."""
    return (rgb - 0.5) / SH_C0


def logit(p: float | np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    return np.log(p / (1 - p))


def knn_init_scales(xyz: np.ndarray) -> np.ndarray:
    """(N, 3) points -> (N,) log scale: log sqrt(mean squared distance to the 3 nearest
    neighbours), squared distances clamped at 1e-7 like graphdeco's distCUDA2 init."""
    from scipy.spatial import cKDTree

    n = len(xyz)
    if n < 2:
        return np.full(n, 0.5 * np.log(1e-7 if n == 0 else 1e-2))
    k = min(4, n)
    d, _ = cKDTree(xyz).query(xyz, k=k)
    d2 = np.maximum((d[:, 1:] ** 2).mean(axis=1), 1e-7)
    return 0.5 * np.log(d2)


class Gaussians:
    """Parameters (``self.p[name]``, leaf tensors requiring grad) and one Adam optimiser with a
    param group per attribute. Adam eps 1e-15 like graphdeco."""

    def __init__(self, params: dict[str, Tensor], lrs: dict[str, float], eps: float = 1e-15):
        self.p = {k: torch.nn.Parameter(params[k].detach().clone().float().contiguous()) for k in PARAMS}
        self.optimizer = torch.optim.Adam(
            [{"params": [self.p[k]], "lr": lrs[k], "name": k} for k in PARAMS], lr=0.0, eps=eps)

    # -- construction ------------------------------------------------------------------------
    @staticmethod
    def init_params(xyz: np.ndarray, rgb: np.ndarray, sh_degree: int, opacity: float) -> dict[str, Tensor]:
        """graphdeco's init from points: colour -> SH DC, rest 0, 3-NN isotropic scales, identity
        rotation, opacity ``opacity``. xyz (N, 3) metres, rgb (N, 3) in [0, 1]."""
        n = len(xyz)
        k1 = (sh_degree + 1) ** 2 - 1
        quats = np.zeros((n, 4))
        quats[:, 0] = 1
        return {
            "means": torch.as_tensor(xyz, dtype=torch.float32),
            "sh_dc": torch.as_tensor(rgb_to_sh(rgb), dtype=torch.float32).reshape(n, 1, 3),
            "sh_rest": torch.zeros(n, k1, 3),
            "opacity": torch.full((n,), float(logit(opacity))),
            "log_scales": torch.as_tensor(np.repeat(knn_init_scales(xyz)[:, None], 3, axis=1), dtype=torch.float32),
            "quats": torch.as_tensor(quats, dtype=torch.float32),
        }

    @staticmethod
    def params_from_cloud(cloud: GaussianCloud, sh_degree: int) -> dict[str, Tensor]:
        """Parameters from a PLY's cloud, SH padded with zeros (or cut) to ``sh_degree``."""
        n = len(cloud)
        k1 = (sh_degree + 1) ** 2 - 1
        rest = np.zeros((n, k1, 3), np.float32)
        m = min(k1, cloud.sh_rest.shape[1])
        rest[:, :m] = cloud.sh_rest[:, :m]
        return {"means": torch.as_tensor(cloud.means), "sh_dc": torch.as_tensor(cloud.sh_dc).reshape(n, 1, 3),
                "sh_rest": torch.as_tensor(rest), "opacity": torch.as_tensor(cloud.opacity_logit),
                "log_scales": torch.as_tensor(cloud.log_scales), "quats": torch.as_tensor(cloud.quats)}

    def to_cloud(self) -> GaussianCloud:
        d = {k: v.detach().cpu().numpy() for k, v in self.p.items()}
        return GaussianCloud(means=d["means"], sh_dc=d["sh_dc"].reshape(-1, 3), sh_rest=d["sh_rest"],
                             opacity_logit=d["opacity"], log_scales=d["log_scales"], quats=d["quats"])

    # -- activated views -----------------------------------------------------------------------
    def __len__(self) -> int:
        return self.p["means"].shape[0]

    @property
    def opacities(self) -> Tensor:
        return torch.sigmoid(self.p["opacity"])

    @property
    def scales(self) -> Tensor:
        return torch.exp(self.p["log_scales"])

    @property
    def quats(self) -> Tensor:
        q = self.p["quats"]
        return q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)

    @property
    def sh(self) -> Tensor:
        """(N, K, 3) all SH coefficients."""
        return torch.cat([self.p["sh_dc"], self.p["sh_rest"]], dim=1)

    # -- edits (parameters and Adam moments together) ----------------------------------------
    def _swap(self, name: str, new: Tensor, moments) -> None:
        """Replace parameter ``name`` by ``new``; ``moments(old) -> new`` maps its Adam moments."""
        group = next(g for g in self.optimizer.param_groups if g["name"] == name)
        old = group["params"][0]
        param = torch.nn.Parameter(new.detach().contiguous())
        state = self.optimizer.state.pop(old, None)
        if state:
            state = dict(state)
            for key in ("exp_avg", "exp_avg_sq"):
                state[key] = moments(state[key]).contiguous()
            self.optimizer.state[param] = state
        group["params"][0] = param
        self.p[name] = param

    def append(self, extra: dict[str, Tensor]) -> None:
        """Append new Gaussians (zero Adam moments for them)."""
        for k in PARAMS:
            e = extra[k].detach().to(self.p[k].dtype)
            self._swap(k, torch.cat([self.p[k].detach(), e]),
                       lambda m, e=e: torch.cat([m, torch.zeros_like(e)]))

    def keep(self, mask: Tensor) -> None:
        """Keep the Gaussians where ``mask`` (N,) bool is true."""
        for k in PARAMS:
            self._swap(k, self.p[k].detach()[mask], lambda m: m[mask])

    def overwrite(self, name: str, value: Tensor) -> None:
        """Set one attribute to ``value`` and zero its Adam moments (graphdeco's opacity reset)."""
        self._swap(name, value, torch.zeros_like)

    def set_lr(self, name: str, lr: float) -> None:
        for g in self.optimizer.param_groups:
            if g["name"] == name:
                g["lr"] = lr
