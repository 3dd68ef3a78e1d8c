"""Versioned model directories and the :class:`MassModel` bundle of all estimators.

A model directory holds::

    config.json      {"format": "busuq.estimation.model", "version": 1, "default_method", "spec",
                      "rls": {...}, "ls": {...}, "dnn": {...}, "paper_dnn": {...}}
    normaliser.json  the z-score normalisers of both networks
    weights.pt       one torch state_dict: keys "dnn.<member>.<param>", "paper.<param>"
    report.json      the training / calibration report

Nothing is pickled except tensors (``torch.load(weights_only=True)``); files are written
atomically into a temporary directory that replaces the target.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import torch

from busuq.estimation.base import Estimate, as_prepared
from busuq.estimation.bus import NOMINAL, BusSpec
from busuq.estimation.dnn import PaperDNN, PhysicsDNN
from busuq.estimation.logs import Log, Prepared
from busuq.estimation.physics import LSEstimator
from busuq.estimation.rls import RLSEstimator
from busuq.utils.textio import read_json

FORMAT = "busuq.estimation.model"
VERSION = 1
METHODS = ("dnn", "rls", "ls", "paper-dnn")


class MassModel:
    """All estimators of one bus (or of the pretrained fleet model) and the default method."""

    def __init__(
        self,
        dnn: PhysicsDNN,
        paper: PaperDNN,
        rls: RLSEstimator,
        ls: LSEstimator,
        default_method: str = "dnn",
        spec: BusSpec = NOMINAL,
        report: dict | None = None,
    ):
        if default_method not in METHODS:
            raise ValueError(f"default_method={default_method!r} is not one of {METHODS}")
        self.dnn, self.paper, self.rls, self.ls = dnn, paper, rls, ls
        self.default_method = default_method
        self.spec = spec
        self.report = report or {}

    def estimator(self, method: str | None = None):
        """The estimator for ``method`` (default: :attr:`default_method`)."""
        method = method or self.default_method
        table = {"dnn": self.dnn, "rls": self.rls, "ls": self.ls, "paper-dnn": self.paper}
        if method not in table:
            raise ValueError(f"method={method!r} is not one of {METHODS}")
        return table[method]

    def predict(self, log: Log | Prepared, method: str | None = None) -> Estimate:
        """Estimate one log's mass with ``method``."""
        return self.estimator(method).predict(as_prepared(log, self.spec))


def _atomic_dir(out: Path, files: dict[str, bytes]) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}."))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def save_model(model: MassModel, out: str | os.PathLike) -> Path:
    """Write a model directory (atomically replaces ``out``)."""
    import io

    dcfg, pcfg = model.dnn.get_config(), model.paper.get_config()
    config = {
        "format": FORMAT,
        "version": VERSION,
        "default_method": model.default_method,
        "spec": model.spec.to_dict(),
        "rls": model.rls.get_config(),
        "ls": {"scale": model.ls.scale_},
        "dnn": {k: v for k, v in dcfg.items() if k != "normaliser"},
        "paper_dnn": {k: v for k, v in pcfg.items() if k != "normaliser"},
    }
    normaliser = {"dnn": dcfg["normaliser"], "paper_dnn": pcfg["normaliser"]}
    state = {f"dnn.{k}": v for k, v in model.dnn.state_dict().items()}
    state.update({f"paper.{k}": v for k, v in model.paper.net_.state_dict().items()})
    buf = io.BytesIO()
    torch.save(state, buf)
    files = {
        "config.json": json.dumps(config, indent=2).encode(),
        "normaliser.json": json.dumps(normaliser, indent=2).encode(),
        "weights.pt": buf.getvalue(),
        "report.json": json.dumps(model.report, indent=2, default=float).encode(),
    }
    return _atomic_dir(Path(out), files)


def load_model(path: str | os.PathLike | None = None) -> MassModel:
    """Load a model directory; ``None`` loads the pretrained model shipped in ``assets/``."""
    if path is None:
        from busuq.assets import path as asset_path

        d = asset_path("estimation", "pretrained")
    else:
        d = Path(path)
    for name in ("config.json", "normaliser.json", "weights.pt"):
        if not (d / name).is_file():
            raise FileNotFoundError(f"model directory {d}: missing {name}")
    cfg = read_json(d / "config.json")
    if cfg.get("format") != FORMAT:
        raise ValueError(
            f"{d / 'config.json'}: key format={cfg.get('format')!r}, expected {FORMAT!r}"
        )
    if cfg.get("version") != VERSION:
        raise ValueError(
            f"{d / 'config.json'}: key version={cfg.get('version')!r}, expected {VERSION}"
        )
    norm = read_json(d / "normaliser.json")
    state = torch.load(d / "weights.pt", weights_only=True)
    spec = BusSpec.from_dict(cfg["spec"])
    dnn = PhysicsDNN.from_config(
        {**cfg["dnn"], "normaliser": norm["dnn"]},
        {k[4:]: v for k, v in state.items() if k.startswith("dnn.")},
        spec,
    )
    paper = PaperDNN.from_config(
        {**cfg["paper_dnn"], "normaliser": norm["paper_dnn"]},
        {k[6:]: v for k, v in state.items() if k.startswith("paper.")},
        spec,
    )
    rls = RLSEstimator.from_config(cfg["rls"], spec)
    ls = LSEstimator(spec)
    ls.scale_ = float(cfg["ls"]["scale"])
    report = read_json(d / "report.json") if (d / "report.json").is_file() else {}
    return MassModel(dnn, paper, rls, ls, cfg["default_method"], spec, report)
