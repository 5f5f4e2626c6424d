"""MLflow model flavour of the MDN: log, register and load networks by ``models:/``/``runs:/`` URI.

A logged model is an MLflow ``pyfunc`` whose only artifact is the network file written by
``MixtureDensityNetwork.save`` (plain config + state dict, no pickled modules). Its
``predict`` takes ``[B, T]`` float32 displacements in metres and returns the mixture as
arrays ``weights [B, K]``, ``means [B, K, 3]`` m, ``precision_factors [B, K, 3, 3]`` 1/m.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

try:  # mlflow is a dependency; PythonModel must be a real base class for pyfunc
    from mlflow.pyfunc import PythonModel
except ImportError:  # pragma: no cover
    PythonModel = object  # type: ignore[misc,assignment]

NETWORK_ARTIFACT = "network"


class MDNPyfunc(PythonModel):
    """``mlflow.pyfunc`` wrapper around a saved ``MixtureDensityNetwork``."""

    def load_context(self, context: Any) -> None:
        from tdcr_mdn.models.network import MixtureDensityNetwork

        self.network = MixtureDensityNetwork.load(context.artifacts[NETWORK_ARTIFACT])

    # np.ndarray: a hint MLflow accepts without deriving a schema (the signature is explicit)
    def predict(
        self, context: Any, model_input: np.ndarray, params: dict[str, Any] | None = None
    ) -> dict[str, np.ndarray]:
        """``[B, T]`` displacements (m) -> ``{weights, means, precision_factors}`` arrays."""
        d = np.asarray(model_input, dtype=np.float32)
        out = self.network.predict(torch.from_numpy(d)).to_numpy()
        return {k: out[k] for k in ("weights", "means", "precision_factors")}


def input_example(network: Any) -> np.ndarray:
    """``[1, T]`` float32: the training-set mean displacement, metres."""
    return network.input_mean.detach().cpu().numpy()[None].astype(np.float32)


def model_signature(network: Any) -> Any:
    """MLflow signature: ``[-1, T]`` float32 in, mixture tensors out."""
    from mlflow.models import infer_signature

    d = input_example(network)
    gmm = network.predict(torch.from_numpy(d)).to_numpy()
    example = {k: gmm[k].astype(np.float32) for k in ("weights", "means", "precision_factors")}
    return infer_signature(d, example)


def log_network(
    network: Any,
    *,
    name: str = "model",
    registered_model_name: str | None = None,
    run_id: str | None = None,
) -> Any:
    """Log ``network`` as a pyfunc model (optionally registering it); return ModelInfo.

    Logs into ``run_id`` if given, else into the active run.
    """
    import mlflow

    with tempfile.TemporaryDirectory() as tmp:
        file = network.save(Path(tmp) / "mdn.pt")
        kwargs: dict[str, Any] = {
            "name": name,
            "python_model": MDNPyfunc(),
            "artifacts": {NETWORK_ARTIFACT: str(file)},
            "signature": model_signature(network),
            "input_example": input_example(network),
            "pip_requirements": [f"torch=={torch.__version__.split('+')[0]}", "numpy"],
            "registered_model_name": registered_model_name,
        }
        active = mlflow.active_run()
        if run_id is None or (active is not None and active.info.run_id == run_id):
            return mlflow.pyfunc.log_model(**kwargs)
        with mlflow.start_run(run_id=run_id, nested=active is not None):
            return mlflow.pyfunc.log_model(**kwargs)


def load_mlflow_network(uri: str, map_location: str | torch.device = "cpu") -> Any:
    """Network behind a ``models:/``, ``runs:/`` or ``mlflow-artifacts:/`` URI.

    The URI may name a logged model (pyfunc directory) or a single checkpoint file.
    """
    import mlflow

    from tdcr_mdn.models.network import MixtureDensityNetwork

    with tempfile.TemporaryDirectory() as tmp:
        try:
            local = Path(mlflow.artifacts.download_artifacts(artifact_uri=uri, dst_path=tmp))
        except Exception as err:  # MLflow raises several types for a missing model/run
            local = None
            error: Exception | None = err
        else:
            error = None
        if local is not None and local.is_file():
            return MixtureDensityNetwork.load(local, map_location=map_location)
        if local is not None and (local / "MLmodel").is_file():
            files = (
                sorted((local / "artifacts").glob("*.pt")) if (local / "artifacts").is_dir() else []
            )
            if len(files) == 1:
                return MixtureDensityNetwork.load(files[0], map_location=map_location)
        try:  # logged models in MLflow 3 live outside the run's artifact folder
            loaded = mlflow.pyfunc.load_model(uri)
        except Exception as err:
            raise ValueError(f"cannot load an MDN from {uri!r}: {error or err}") from err
        wrapped = loaded.unwrap_python_model()
        if not isinstance(wrapped, MDNPyfunc):
            raise ValueError(f"{uri!r} is not a tdcr-mdn model ({type(wrapped).__name__})")
        return wrapped.network
