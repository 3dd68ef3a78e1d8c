"""Neural mass estimators: the paper's per-sample DNN (baseline) and the physics-informed ensemble.

``PaperDNN`` (the paper's section 3.1.2, a documented baseline): per valid sample the z-scored
inputs ``[v, dv/dt, T, a_sensor]`` (braking excluded) go through 10 hidden layers of
100, 90, ..., 10 LeakyReLU units to one output (the z-scored mass); L2 regularisation as
weight decay. A log's estimate is the mean of its per-sample outputs.

``PhysicsDNN`` (busuq's estimator, method ``"dnn"``): per log, the physics-informed features of
:func:`busuq.estimation.physics.log_features` (the 4-parameter Eq. 14 least squares, its
efficiency signature and offsets, 120 s window estimates, data statistics) are z-scored and
fed to an ensemble of small MLPs that output a log-mass correction ``delta`` and a log
standard deviation (Gaussian negative log-likelihood). The estimate is
``m_ls * exp(mean(delta) + offset)``; its uncertainty combines the members' predicted
variance and their spread. Calibration to one bus (``calibrate``) learns ``offset`` (mostly
the bus's torque gain, unobservable without labels) and fine-tunes the members with an L2
pull towards the pretrained weights.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from busuq.estimation.base import Estimate, as_prepared
from busuq.estimation.bus import NOMINAL, BusSpec
from busuq.estimation.logs import Log, Prepared
from busuq.estimation.physics import FEATURE_NAMES, M_REF_KG, fit_ls, log_features

PAPER_LAYERS = (100, 90, 80, 70, 60, 50, 40, 30, 20, 10)


def paper_network(layers: tuple[int, ...] = PAPER_LAYERS, slope: float = 0.01) -> nn.Sequential:
    """The paper's MLP: 4 inputs, LeakyReLU hidden layers ``layers``, 1 output."""
    mods: list[nn.Module] = []
    n_in = 4
    for h in layers:
        mods += [nn.Linear(n_in, h), nn.LeakyReLU(slope)]
        n_in = h
    mods.append(nn.Linear(n_in, 1))
    return nn.Sequential(*mods)


def member_network(n_in: int, hidden: tuple[int, ...] = (64, 64)) -> nn.Sequential:
    """One ensemble member: SiLU MLP ``n_in -> hidden -> 2`` (correction, log sigma)."""
    mods: list[nn.Module] = []
    d = n_in
    for h in hidden:
        mods += [nn.Linear(d, h), nn.SiLU()]
        d = h
    last = nn.Linear(d, 2)
    nn.init.normal_(last.weight, std=1e-3)
    nn.init.zeros_(last.bias)
    with torch.no_grad():
        last.bias[1] = np.log(0.01)
    mods.append(last)
    return nn.Sequential(*mods)


def _progress(total: int, desc: str, show: bool):
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, leave=False)


def train_minibatch(net: nn.Module, x: torch.Tensor, y: torch.Tensor, loss_fn, *,
                    epochs: int, batch_size: int, lr: float, weight_decay: float, seed: int,
                    bar=None) -> None:
    """The one training loop of the estimators: Adam, cosine learning-rate decay over all
    steps, a fresh permutation of the rows per epoch from ``torch.Generator(seed)``.

    Args:
        net: the network (trained in place, left in eval mode).
        x, y: inputs and targets, one row per sample.
        loss_fn: ``loss_fn(net, x_batch, y_batch) -> scalar tensor``.
        bar: a tqdm bar to advance per step, or None.
    """
    n = x.shape[0]
    steps = epochs * ((n + batch_size - 1) // batch_size)
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, steps))
    net.train()
    for _ in range(epochs):
        perm = torch.randperm(n, generator=gen)
        for i in range(0, n, batch_size):
            idx = perm[i : i + batch_size]
            loss = loss_fn(net, x[idx], y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            if bar is not None:
                bar.update(1)
    net.eval()


class PaperDNN:
    """The paper's per-sample DNN (baseline). Fitted state: ``net_``, ``x_mean_``, ...

    Args:
        epochs: passes over the (sub-sampled) training samples.
        max_samples: at most this many samples are drawn from the training logs.
        weight_decay: L2 coefficient.
        lr: Adam learning rate.
        seed: torch/numpy seed (same seed, same weights).
        spec: nominal constants used by the preprocessing.
    """

    name = "paper-dnn"

    def __init__(
        self,
        epochs: int = 6,
        max_samples: int = 200_000,
        weight_decay: float = 1e-5,
        lr: float = 1e-3,
        seed: int = 0,
        spec: BusSpec = NOMINAL,
    ) -> None:
        self.epochs = epochs
        self.max_samples = max_samples
        self.weight_decay = weight_decay
        self.lr = lr
        self.seed = seed
        self.spec = spec
        self.net_: nn.Sequential | None = None

    @staticmethod
    def inputs(prep: Prepared) -> np.ndarray:
        """Per-sample inputs ``[v, dv/dt, T, a_sensor]``, shape (k, 4)."""
        return np.column_stack([prep.speed_mps, prep.dvdt_mps2, prep.torque_nm, prep.accel_mps2])

    def fit(
        self,
        logs: list[Log | Prepared],
        masses_kg: np.ndarray | None = None,
        progress: bool = False,
        init: bool = True,
    ) -> PaperDNN:
        """Train on all valid samples of labelled logs (``init=False`` fine-tunes)."""
        from busuq.estimation.base import labels_of

        preps = [as_prepared(lg, self.spec) for lg in logs]
        labels = labels_of(preps, masses_kg)
        xs, ys = [], []
        for p, m in zip(preps, labels, strict=True):
            xs.append(self.inputs(p))
            ys.append(
                p.mass_timeline_kg if p.mass_timeline_kg is not None else np.full(len(p.time_s), m)
            )
        x, y = np.vstack(xs), np.concatenate(ys)
        rng = np.random.default_rng(self.seed)
        if x.shape[0] > self.max_samples:
            sel = rng.choice(x.shape[0], self.max_samples, replace=False)
            x, y = x[sel], y[sel]
        torch.manual_seed(self.seed)
        if init or self.net_ is None:
            self.x_mean_, self.x_std_ = x.mean(0), x.std(0) + 1e-9
            self.y_mean_, self.y_std_ = float(y.mean()), float(y.std() + 1e-9)
            self.net_ = paper_network()
        xt = torch.tensor((x - self.x_mean_) / self.x_std_, dtype=torch.float32)
        yt = torch.tensor((y - self.y_mean_) / self.y_std_, dtype=torch.float32)[:, None]
        bs = 512
        bar = _progress(self.epochs * ((xt.shape[0] + bs - 1) // bs), "paper-dnn", progress)
        train_minibatch(self.net_, xt, yt, lambda net, xb, yb: nn.functional.mse_loss(net(xb), yb),
                        epochs=self.epochs, batch_size=bs, lr=self.lr,
                        weight_decay=self.weight_decay, seed=self.seed, bar=bar)
        if bar is not None:
            bar.close()
        return self

    def predict(self, log: Log | Prepared) -> Estimate:
        """Mean of the per-sample outputs over the valid samples."""
        if self.net_ is None:
            raise ValueError("PaperDNN is not fitted: call fit() or load a model directory")
        prep = as_prepared(log, self.spec)
        x = (self.inputs(prep) - self.x_mean_) / self.x_std_
        with torch.no_grad():
            out = self.net_(torch.tensor(x, dtype=torch.float32)).numpy()[:, 0]
        per = out * self.y_std_ + self.y_mean_
        unc = float(np.std(per))
        return Estimate(
            float(np.mean(per)),
            self.name,
            prep.valid_s,
            unc,
            prep.removed,
            prep.n_total,
            prep.source,
        )

    def get_config(self) -> dict:
        """Hyperparameters and normaliser (JSON-ready)."""
        return {
            "layers": list(PAPER_LAYERS),
            "epochs": self.epochs,
            "max_samples": self.max_samples,
            "weight_decay": self.weight_decay,
            "lr": self.lr,
            "seed": self.seed,
            "normaliser": {
                "x_mean": self.x_mean_.tolist(),
                "x_std": self.x_std_.tolist(),
                "y_mean": self.y_mean_,
                "y_std": self.y_std_,
            },
        }

    @classmethod
    def from_config(cls, cfg: dict, state: dict, spec: BusSpec = NOMINAL) -> PaperDNN:
        """Rebuild from :meth:`get_config` and a state_dict."""
        est = cls(
            int(cfg["epochs"]),
            int(cfg["max_samples"]),
            float(cfg["weight_decay"]),
            float(cfg["lr"]),
            int(cfg["seed"]),
            spec,
        )
        nm = cfg["normaliser"]
        est.x_mean_, est.x_std_ = np.array(nm["x_mean"]), np.array(nm["x_std"])
        est.y_mean_, est.y_std_ = float(nm["y_mean"]), float(nm["y_std"])
        est.net_ = paper_network(tuple(cfg["layers"]))
        est.net_.load_state_dict(state)
        est.net_.eval()
        return est


class PhysicsDNN:
    """Physics-informed ensemble (method ``"dnn"``). Fitted state: ``members_``, ``mean_``, ...

    Args:
        n_members: ensemble size.
        hidden: hidden layer widths of each member.
        epochs: full-batch Adam steps are ``epochs`` passes of mini-batches of 256.
        lr: Adam learning rate.
        weight_decay: L2 coefficient.
        seed: seed (member i uses ``seed + i``).
        spec: nominal constants used by the preprocessing.
    """

    name = "dnn"

    def __init__(
        self,
        n_members: int = 5,
        hidden: tuple[int, ...] = (32, 32),
        epochs: int = 150,
        lr: float = 2e-3,
        weight_decay: float = 1e-3,
        seed: int = 0,
        spec: BusSpec = NOMINAL,
    ) -> None:
        self.n_members = n_members
        self.hidden = tuple(hidden)
        self.epochs = epochs
        self.lr = lr
        self.weight_decay = weight_decay
        self.seed = seed
        self.spec = spec
        self.offset_ = 0.0
        self.extra_var_ = 0.0
        self.members_: list[nn.Sequential] | None = None

    # ---- data ------------------------------------------------------------------------------
    def features(self, logs: list[Log | Prepared]) -> tuple[np.ndarray, np.ndarray]:
        """Features (n, F) and the LS masses (n,) in kg of the logs."""
        feats = np.array([log_features(as_prepared(lg, self.spec)) for lg in logs])
        return feats, M_REF_KG * np.exp(feats[:, 0])

    def _train(
        self,
        f: np.ndarray,
        target: np.ndarray,
        epochs: int,
        lr: float,
        anchor: list[dict] | None = None,
        anchor_weight: float = 0.0,
        progress: bool = False,
    ) -> None:
        x = torch.tensor((f - self.mean_) / self.std_, dtype=torch.float32)
        t = torch.tensor(target, dtype=torch.float32)
        n = x.shape[0]
        bs = min(256, n)
        steps_per = (n + bs - 1) // bs
        bar = _progress(self.n_members * epochs * steps_per, "dnn", progress)
        for i, net in enumerate(self.members_):
            ref = None
            if anchor is not None:
                ref = {k: v.detach().clone() for k, v in anchor[i].items()}

            def loss_fn(net, xb, tb, ref=ref):
                out = net(xb)
                mu, logs = out[:, 0], out[:, 1].clamp(-8.0, 2.0)
                loss = torch.mean(0.5 * ((tb - mu) / torch.exp(logs)) ** 2 + logs)
                if ref is not None:  # L2-SP: a pull towards the anchor's weights
                    pen = sum(torch.sum((p - ref[k]) ** 2) for k, p in net.named_parameters())
                    loss = loss + anchor_weight * pen
                return loss

            train_minibatch(net, x, t, loss_fn, epochs=epochs, batch_size=bs, lr=lr,
                            weight_decay=self.weight_decay, seed=self.seed + 1000 + i, bar=bar)
        if bar is not None:
            bar.close()

    def fit_features(
        self,
        f: np.ndarray,
        m_ls: np.ndarray,
        labels: np.ndarray,
        progress: bool = False,
        extra_var: float = 0.0,
    ) -> PhysicsDNN:
        """Train from precomputed features (n, F), LS masses (n,) and labels (n,) in kg.

        ``extra_var`` is a log-mass variance added to every prediction for what the labels
        leave out: the pretrained model is trained on simulated labels ``gain x mass`` (the
        torque gain, unobservable without labels, removed from the target), so its
        uncertainty adds the gain prior's variance ``0.06**2 / 12``.
        """
        if f.ndim != 2 or f.shape[1] != len(FEATURE_NAMES):
            raise ValueError(f"features have shape {f.shape}, expected (n, {len(FEATURE_NAMES)})")
        self.mean_ = f.mean(0)
        self.std_ = f.std(0) + 1e-6
        self.members_ = []
        for i in range(self.n_members):
            torch.manual_seed(self.seed + i)
            self.members_.append(member_network(f.shape[1], self.hidden))
        self.offset_ = 0.0
        self.extra_var_ = float(extra_var)
        self._train(f, np.log(labels / m_ls), self.epochs, self.lr, progress=progress)
        return self

    def fit(
        self,
        logs: list[Log | Prepared],
        masses_kg: np.ndarray | None = None,
        progress: bool = False,
    ) -> PhysicsDNN:
        """Train the ensemble on labelled logs (labels: ``mass_kg`` or the true mean mass)."""
        from busuq.estimation.base import labels_of

        f, m_ls = self.features(logs)
        return self.fit_features(f, m_ls, labels_of(logs, masses_kg), progress)

    def calibrate_features(
        self,
        f: np.ndarray,
        m_ls: np.ndarray,
        labels: np.ndarray,
        *,
        epochs: int = 60,
        lr: float = 3e-4,
        anchor_weight: float = 1e-3,
        progress: bool = False,
    ) -> PhysicsDNN:
        """Adapt to one bus: learn ``offset_``, then fine-tune with an L2-SP pull."""
        if self.members_ is None:
            raise ValueError("PhysicsDNN is not fitted: call fit() or load a model directory")
        delta = self._members_out(f)[0].mean(0)
        target = np.log(labels / m_ls)
        self.offset_ = float(np.mean(target - delta))
        self.extra_var_ = float(np.var(target - delta) / max(1, len(target)))
        if epochs > 0:
            anchor = [dict(net.named_parameters()) for net in self.members_]
            self._train(f, target - self.offset_, epochs, lr, anchor, anchor_weight, progress)
        return self

    # ---- inference ---------------------------------------------------------------------------
    def _members_out(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = torch.tensor((np.atleast_2d(f) - self.mean_) / self.std_, dtype=torch.float32)
        with torch.no_grad():
            outs = np.stack([net(x).numpy() for net in self.members_])  # (M, n, 2)
        return outs[..., 0], np.exp(np.clip(outs[..., 1], -8.0, 2.0))

    def predict_features(self, f: np.ndarray, m_ls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Masses (n,) and one-sigma uncertainties (n,) in kg from features."""
        mu, sig = self._members_out(f)
        d = mu.mean(0) + self.offset_
        var = (sig**2).mean(0) + mu.var(0) + self.extra_var_
        m = m_ls * np.exp(d)
        return m, m * np.sqrt(var)

    def predict(self, log: Log | Prepared) -> Estimate:
        """Estimate the mass of one log."""
        if self.members_ is None:
            raise ValueError("PhysicsDNN is not fitted: call fit() or load a model directory")
        prep = as_prepared(log, self.spec)
        f = log_features(prep)
        m_ls = fit_ls(prep.x_s, prep.y_s).mass_kg
        m, s = self.predict_features(f[None], np.array([m_ls]))
        return Estimate(
            float(m[0]),
            self.name,
            prep.valid_s,
            float(s[0]),
            prep.removed,
            prep.n_total,
            prep.source,
        )

    def get_config(self) -> dict:
        """Hyperparameters, normaliser and calibration offset (JSON-ready)."""
        return {
            "n_members": self.n_members,
            "hidden": list(self.hidden),
            "epochs": self.epochs,
            "lr": self.lr,
            "weight_decay": self.weight_decay,
            "seed": self.seed,
            "offset": self.offset_,
            "extra_var": self.extra_var_,
            "feature_names": list(FEATURE_NAMES),
            "normaliser": {"mean": self.mean_.tolist(), "std": self.std_.tolist()},
        }

    def state_dict(self) -> dict[str, torch.Tensor]:
        """All members' weights, keys ``"<i>.<param>"``."""
        return {
            f"{i}.{k}": v
            for i, net in enumerate(self.members_)
            for k, v in net.state_dict().items()
        }

    @classmethod
    def from_config(cls, cfg: dict, state: dict, spec: BusSpec = NOMINAL) -> PhysicsDNN:
        """Rebuild from :meth:`get_config` and :meth:`state_dict`."""
        if list(cfg["feature_names"]) != list(FEATURE_NAMES):
            raise ValueError("model feature_names do not match this busuq version's features")
        est = cls(
            int(cfg["n_members"]),
            tuple(cfg["hidden"]),
            int(cfg["epochs"]),
            float(cfg["lr"]),
            float(cfg["weight_decay"]),
            int(cfg["seed"]),
            spec,
        )
        est.offset_ = float(cfg["offset"])
        est.extra_var_ = float(cfg.get("extra_var", 0.0))
        est.mean_ = np.array(cfg["normaliser"]["mean"])
        est.std_ = np.array(cfg["normaliser"]["std"])
        est.members_ = []
        for i in range(est.n_members):
            net = member_network(len(FEATURE_NAMES), est.hidden)
            net.load_state_dict(
                {k.split(".", 1)[1]: v for k, v in state.items() if k.split(".", 1)[0] == str(i)}
            )
            net.eval()
            est.members_.append(net)
        return est
