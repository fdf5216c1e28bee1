"""Save and load a fitted manifold as one pickle-free ``.npz`` file: latent points, inducing
inputs, kernel parameters, the fit's config, the pose frames with their standardization and
skeleton, and hashes of the data. The decoder's matrices are recomputed on load (deterministic,
and a fraction of a second), which keeps the file small."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..errors import MotionManifoldError
from ..features.frames import PoseFrames, frames_from_arrays, frames_to_arrays
from ..fileio import atomic_write_bytes
from .decoder import GPDecoder
from .gplvm import FittedGPLVM, GPLVMConfig, IterationLog, make_decoder
from .kernels import RBFParams
from .settings import DTYPE, JitterSettings

FORMAT = "motionmanifold.manifold/1"


@dataclass(frozen=True, eq=False)
class Manifold:
    """A fitted GPLVM together with the pose frames it embeds."""

    model: FittedGPLVM
    frames: PoseFrames

    @property
    def decoder(self) -> GPDecoder:
        return self.model.decoder

    @property
    def X(self) -> np.ndarray:
        return self.model.X

    def data_hash(self) -> str:
        return pose_hash(self.frames)


def pose_hash(frames: PoseFrames) -> str:
    h = hashlib.sha256(np.ascontiguousarray(frames.Y).tobytes())
    h.update(json.dumps(frames.hashes, sort_keys=True).encode())
    return h.hexdigest()


def save_manifold(manifold: Manifold, path: str | Path) -> None:
    m = manifold.model
    arrays, frames_meta = frames_to_arrays(manifold.frames)
    arrays = {f"frames_{k}": v for k, v in arrays.items()}
    arrays["X"] = m.X
    if m.Z is not None:
        arrays["Z"] = m.Z
    arrays["log_variance"] = np.array(float(m.params.log_variance))
    arrays["log_lengthscales"] = m.params.log_lengthscales.detach().cpu().numpy()
    arrays["log_noise"] = np.array(float(m.params.log_noise))
    meta = {
        "format": FORMAT,
        "config": m.config.as_dict(),
        "objective": m.objective,
        "jitter": m.jitter,
        # what the decoder's factorisation added: a load factorises the same matrix, whatever
        # rounding the loading machine's BLAS kernels do (absent in older files: 0, escalate if needed)
        "decoder_jitter": m.decoder.jitter,
        "fit_seconds": m.fit_seconds,
        "history": [[h.iteration, h.objective, h.seconds, h.stage] for h in m.history],
        "data_hash": pose_hash(manifold.frames),
        "frames": frames_meta,
    }
    arrays["meta_json"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    atomic_write_bytes(path, buf.getvalue())


def load_manifold(path: str | Path, device: str = "cpu") -> Manifold:
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise MotionManifoldError(f"{p}: not a readable manifold file ({e})") from None
    if "meta_json" not in arrays:
        raise MotionManifoldError(f"{p}: not a manifold file (no metadata)")
    meta = json.loads(str(arrays["meta_json"]))
    if meta.get("format") != FORMAT:
        raise MotionManifoldError(
            f"{p}: manifold format {meta.get('format')!r}, this version reads {FORMAT!r}"
        )
    frames = frames_from_arrays(
        {k.removeprefix("frames_"): v for k, v in arrays.items() if k.startswith("frames_")}, meta["frames"]
    )
    if pose_hash(frames) != meta["data_hash"]:
        raise MotionManifoldError(f"{p}: data hash mismatch (file corrupted?)")
    cfg_dict = dict(meta["config"])
    cfg_dict["jitter"] = JitterSettings(**cfg_dict["jitter"])
    cfg_dict["device"] = device
    # a manifold fitted before the acceleration prior existed was fitted without it (not with
    # whatever today's default is)
    cfg_dict.setdefault("temporal_acceleration", 0.0)
    config = GPLVMConfig(**cfg_dict)
    dev = torch.device(device)
    params = RBFParams(
        torch.tensor(float(arrays["log_variance"]), dtype=DTYPE, device=dev),
        torch.as_tensor(arrays["log_lengthscales"], dtype=DTYPE, device=dev),
        torch.tensor(float(arrays["log_noise"]), dtype=DTYPE, device=dev),
    )
    X = arrays["X"]
    Z = arrays.get("Z")
    decoder = make_decoder(
        torch.as_tensor(X, dtype=DTYPE, device=dev),
        frames.Y,
        params,
        None if Z is None else torch.as_tensor(Z, dtype=DTYPE, device=dev),
        config.jitter,
        fit_jitter=float(meta.get("decoder_jitter", 0.0)),
    )
    model = FittedGPLVM(
        config=config,
        X=X,
        params=params,
        Z=Z,
        objective=float(meta["objective"]),
        history=tuple(IterationLog(int(i), float(o), float(s), str(g)) for i, o, s, g in meta["history"]),
        jitter=float(meta["jitter"]),
        fit_seconds=float(meta["fit_seconds"]),
        decoder=decoder,
    )
    return Manifold(model=model, frames=frames)
