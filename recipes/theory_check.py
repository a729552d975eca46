"""Check the paper's closed-form results by optimisation (issue 5, section 2).

For the 2-D linear Gaussian specialisation (paper App. "Two-dimensional closed-form specialization") and
the two 3-D models (App. "Two training distributions with different selected spectra"), fit a linear
encoder A, a linear predictor (P, h) and, for Lambda-Reg, the target logits, by a gradient method on the
expected objective (closed-form prediction loss + lambda * expected statistic over uniform directions),
from a random start, at several small noise scales eta. Compare with the closed forms:

* isotropic target: K -> q I (and the O(eta) expansion of Eq. ``Kexp``), u_B -> delta, Regret -> 2 delta^2;
* learned target: K -> q diag(1 + b, 1 - b), u_T -> (c - kappa)/(c + kappa), Delta_imp(c, kappa) with its
  sign rule; the reverse ordering rho_1 > rho_2; the rescaling path of Prop. "path";
* 3-D: selected spectra (3/2, 3/4, 3/4) and (6/5, 6/5, 3/5), metric -> q I, regret -> 0.

Every "limit" row must have |computed - closed form| <= tol_factor * eta, every first-order row
<= tol_factor * eta^2, and the "order" rows fit the convergence order (slope of log error vs log eta).

Configuration: recipes/configs/theory_check.yaml (every key is a hydra override, e.g. ``n=256``,
``'kappas_2d=[2.0,3.0]'``, ``optimizer=adam``); ``checks=quick`` (recipes/configs/checks/quick.yaml) is the
subset of the tests.

Run:   python recipes/theory_check.py                 (about a minute on one core)
       python recipes/theory_check.py checks=quick out_dir=/tmp/tc
Writes out_dir/theory_check.md and out_dir/theory_check.json and prints the table.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from aniso_rl.files import atomic_write_json, atomic_write_text
from aniso_rl.validation import check_booleans
from aniso_rl.theory import expected as ex
from aniso_rl.theory import linear_gaussian_2d as lg2
from aniso_rl.theory.linear_gaussian import isotropic_gram_first_order
from aniso_rl.theory.optimisation import fit_linear_model
from aniso_rl.theory.spectrum import select_rank, two_spectrum_models


@dataclass
class Row:
    section: str
    quantity: str
    eta: float | None
    computed: object
    closed_form: object
    error: float
    tol: float
    passed: bool


def _num(x):
    if isinstance(x, torch.Tensor):
        return x.tolist()
    return x


def _err(a, b) -> float:
    a = torch.as_tensor(a, dtype=torch.float64)
    b = torch.as_tensor(b, dtype=torch.float64)
    return float((a - b).abs().max())


class Table:
    def __init__(self, tol_factor: float):
        self.rows: list[Row] = []
        self.tol_factor = tol_factor

    def add(self, section, quantity, eta, computed, closed, *, tol=None, order: int = 1):
        """A row; default tol = tol_factor * eta^order (order 0: tol must be given)."""
        err = _err(computed, closed)
        if tol is None:
            tol = self.tol_factor * eta**order
        self.rows.append(Row(section, quantity, eta, _num(computed), _num(closed), err, tol, bool(err <= tol)))

    def add_bool(self, section, quantity, eta, value: bool, expected: bool = True):
        self.rows.append(Row(section, quantity, eta, bool(value), bool(expected), 0.0 if value == expected else 1.0, 0.0, value == expected))

    def add_orders(self, sections: set[str], expected_order: float, band: float = 0.25):
        """Fit log|error| ~ p log(eta) per (section, quantity) over >= 3 etas with errors above round-off;
        pass if p >= expected_order - band (convergence at least at that order)."""
        groups: dict[tuple[str, str], list[Row]] = {}
        for r in self.rows:
            if r.section in sections and r.eta is not None and not isinstance(r.computed, bool):
                groups.setdefault((r.section, r.quantity), []).append(r)
        for (sec, qty), rows in groups.items():
            # errors at the optimiser's precision (~1e-8) carry no rate information: such a quantity is
            # exact at every eta (e.g. u_T in the reverse ordering) and gets no order row.
            pts = [(math.log(r.eta), math.log(r.error)) for r in rows if r.error > 1e-7]
            if len(pts) < 3:
                continue
            mx = sum(p[0] for p in pts) / len(pts)
            my = sum(p[1] for p in pts) / len(pts)
            slope = sum((x - mx) * (y - my) for x, y in pts) / sum((x - mx) ** 2 for x, _ in pts)
            ok = slope >= expected_order - band
            self.rows.append(Row(sec, f"order p of |error| ~ eta^p: {qty}", None, round(slope, 3), expected_order, max(0.0, expected_order - slope), band, ok))


def _fmt(x) -> str:
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, float):
        return f"{x:.6g}"
    if isinstance(x, list):
        flat = torch.as_tensor(x, dtype=torch.float64)
        if flat.ndim == 2 and bool((flat - torch.diag(torch.diagonal(flat))).abs().max() < 5e-7):
            flat = torch.diagonal(flat)  # show diagonal matrices by their diagonal
            return "diag(" + ", ".join(f"{v:.5g}" for v in flat.tolist()) + ")"
        return "[" + ", ".join(f"{v:.5g}" for v in flat.reshape(-1).tolist()) + "]"
    return str(x)


def check_expected(t: Table, cfg) -> None:
    n = cfg["n"]
    quad = ex.lewm_quadrature(dtype=torch.float64)
    q = ex.expected_statistic_minimizer(n, quad)
    c_n = ex.curvature(n, quad)
    sec = "statistic"
    t.add(sec, f"r_N'(q) at q = {q:.6f} (N={n})", None, float(ex.expected_statistic_derivative(q, n, quad)), 0.0, tol=1e-10)
    t.add_bool(sec, "0 < q < 1", None, 0 < q < 1)
    t.add_bool(sec, "c_N = r_N''(q) > 0", None, c_n > 0)
    t.add_bool(sec, "r_N'(0) < 0 for all 58 <= N <= 4096 (paper's sufficient condition)", None,
               bool((torch.stack([ex.expected_statistic_derivative(0.0, m, quad) for m in range(58, 4097)]) < 0).all()))
    scan = next(m for m in range(1, 10_000) if float(ex.expected_statistic_derivative(0.0, m, quad)) < 0)
    t.add(sec, "smallest N with r_N'(0) < 0: scan vs floor(S0/S1) + 1, S0/S1 = %.4f" % ex.batch_threshold(quad), None,
          float(scan), float(ex.min_batch_size(quad)), tol=0.0)
    t.add(sec, f"c_N = r_N''(q) = {c_n:.6g} vs central difference of r_N'", None,
          (float(ex.expected_statistic_derivative(q + 1e-6, n, quad)) - float(ex.expected_statistic_derivative(q - 1e-6, n, quad))) / 2e-6,
          c_n, tol=1e-6 * c_n)
    gen = torch.Generator().manual_seed(cfg["seed"])
    for d in (2, 3):
        e = torch.randn(d, d, generator=gen, dtype=torch.float64)
        e = (e + e.T) / 2
        rule = ex.sphere_rule(d, 64 if d == 2 else 24)
        h = 1e-3
        eye = torch.eye(d, dtype=torch.float64)

        def reg(s):
            return float(ex.expected_regularizer(q * eye + s * e, n, quad, rule=rule))

        numeric = (reg(h) - 2 * reg(0.0) + reg(-h)) / h**2
        closed = float(ex.hessian_form(e, c_n))
        t.add(sec, f"Hessian D^2 Reg(qI)[E,E], D={d} (central difference, h=1e-3)", None, numeric, closed, tol=1e-5 * abs(closed))


def _fit(model, eta, kappa, cfg, optimizer=None, max_iter=None):
    return fit_linear_model(
        model, eta, lam=cfg["lam"], kappa=kappa, n=cfg["n"], optimizer=optimizer or cfg["optimizer"],
        max_iter=max_iter or cfg["max_iter"], seed=cfg["seed"],
    )


def check_2d(t: Table, cfg) -> dict:
    n, lam, delta = cfg["n"], cfg["lam"], cfg["delta"]
    rho1, rho2 = cfg["rho"]
    model = lg2.specialization(delta, rho1, rho2, cfg["tau2"])
    q, c_n = ex.expected_statistic_minimizer(n), ex.curvature(n)
    c = lg2.condition_number(delta)
    baseline = {}
    sec = "2-D isotropic"
    for eta in cfg["etas_2d"]:
        fit = _fit(model, eta, 1.0, cfg)
        baseline[eta] = fit
        k = fit.gram(model)
        u = float(fit.action(model))
        t.add(sec, "K / q -> I", eta, k / q, torch.eye(2))
        t.add(f"{sec} (first order)", "K vs qI - eta/(lam c_N)(2R_0 - tr(R_0)/2 I) [Eq. Kexp]", eta, k,
              isotropic_gram_first_order(model.noise_shape, eta, lam, q, c_n), order=2)
        beta = float((k[0, 0] - k[1, 1]) / (k[0, 0] + k[1, 1]))
        t.add(f"{sec} (first order)", "beta = (c1-c2)/(c1+c2) vs eta(rho2-rho1)/(lam q c_N) [Eq. betaexp]", eta, beta,
              lg2.baseline_beta_first_order(eta, lam, q, c_n, rho1, rho2), order=2)
        t.add(sec, "u_B -> delta", eta, u, lg2.baseline_action_limit(delta))
        t.add(sec, "Regret(u_B) -> 2 delta^2", eta, float(model.task_regret(u)), lg2.baseline_regret_limit(delta))
        t.add(sec, "L_pred = (eta/2) tr(K R_0) (exact at the optimum)", eta, fit.prediction_loss,
              0.5 * eta * float(torch.trace(k @ model.noise_shape)), tol=1e-6 * eta)
        m = fit.metric()
        dvec = model.residual
        jz = lambda uu: float((dvec + model.control * uu) @ m @ (dvec + model.control * uu))  # noqa: E731
        t.add_bool(sec, "latent cost prefers u_B to 0, task cost prefers 0", eta, jz(u) < jz(0.0) and float(model.task_regret(u)) > 0)
    sec = "2-D learned target"
    for kappa in cfg["kappas_2d"]:
        b = lg2.target_bound(kappa)
        for eta in cfg["etas_2d"]:
            fit = _fit(model, eta, kappa, cfg)
            k = fit.gram(model)
            u = float(fit.action(model))
            t.add(f"{sec} kappa={kappa:g}", "K / q -> diag(1+b, 1-b)", eta, k / q, lg2.target_gram_limit(1.0, kappa, rho1, rho2))
            t.add(f"{sec} kappa={kappa:g}", "sorted target variances -> (1+b, 1-b)", eta,
                  sorted(fit.variances.tolist(), reverse=True), [1 + b, 1 - b])
            t.add(f"{sec} kappa={kappa:g}", "u_T -> (c-kappa)/(c+kappa)", eta, u, lg2.target_action_limit(c, kappa, rho1, rho2))
            reg_t = float(model.task_regret(u))
            t.add(f"{sec} kappa={kappa:g}", "Regret(u_T) -> 2((c-kappa)/(c+kappa))^2", eta, reg_t, lg2.target_regret_limit(c, kappa, rho1, rho2))
            reg_b = float(model.task_regret(float(baseline[eta].action(model))))
            t.add(f"{sec} kappa={kappa:g}", "Regret_B - Regret_T -> Delta_imp(c, kappa) [Eq. gain]", eta, reg_b - reg_t, lg2.improvement_factored(c, kappa))
        sign = lg2.improvement_sign(c, kappa)
        eta_min = min(cfg["etas_2d"])
        fit_b, fit_t = baseline[eta_min], _fit(model, eta_min, kappa, cfg)
        diff = float(model.task_regret(float(fit_b.action(model)))) - float(model.task_regret(float(fit_t.action(model))))
        observed = 0 if abs(diff) <= cfg["tol_factor"] * eta_min else (1 if diff > 0 else -1)
        t.add(f"{sec} kappa={kappa:g}", f"sign of the improvement at eta={eta_min:g} (rule: +1 iff 1<kappa<c^2={c**2:g})", eta_min,
              float(observed), float(sign), tol=0.0)
    sec = f"2-D reverse order rho=({rho2:g},{rho1:g})"
    kappa = cfg["reverse_kappa"]
    rev = lg2.specialization(delta, rho2, rho1, cfg["tau2"])
    for eta in cfg["etas_2d"]:
        fit = _fit(rev, eta, kappa, cfg)
        u = float(fit.action(rev))
        t.add(f"{sec} kappa={kappa:g}", "K / q -> diag(1-b, 1+b)", eta, fit.gram(rev) / q, lg2.target_gram_limit(1.0, kappa, rho2, rho1))
        t.add(f"{sec} kappa={kappa:g}", "u_T -> (c kappa - 1)/(c kappa + 1)", eta, u, lg2.target_action_limit(c, kappa, rho2, rho1))
        t.add_bool(f"{sec} kappa={kappa:g}", "Regret(u_T) > Regret(u_B) limit 2 delta^2", eta, float(rev.task_regret(u)) > lg2.baseline_regret_limit(delta))
    return {"model": model, "baseline": baseline, "q": q}


def check_path(t: Table, cfg, ctx) -> None:
    model, q = ctx["model"], ctx["q"]
    rho1, rho2 = cfg["rho"]
    eta = cfg["path_eta"]
    fit = ctx["baseline"].get(eta) or _fit(model, eta, 1.0, cfg)
    k = fit.gram(model)
    c1, c2 = float(k[0, 0]), float(k[1, 1])
    # The path starts from the canonical baseline encoder A_B = diag(sqrt(c1), sqrt(c2)) Sigma^(-1/2): rotate
    # the fitted latent by the polar factor O of A Sigma^(1/2) = O K^(1/2) (losses and plans are invariant).
    b = fit.encoder @ model.sigma_sqrt
    o = b @ torch.linalg.inv(torch.diag(torch.diagonal(k).sqrt()))
    a_b, p_b, g_b = o.T @ fit.encoder, o.T @ fit.pred_state @ o, o.T @ fit.pred_action
    u_b = float(model.planned_action(a_b, p_b, g_b, eta))
    sec = f"path (Prop. path), eta={eta:g}"
    base_pred = model.prediction_loss(a_b, p_b, g_b, eta)
    base_reg = float(ex.expected_regularizer(model.feature_covariance(a_b), cfg["n"]))
    # The path identities hold at the exact optimum; a fit stopped at gradient norm g is off by about
    # 5 g in u (|grad(u - u_B)| = 1.49 over the smallest non-symmetric Hessian eigenvalue 0.099 bounds
    # it by 15 g), so the tolerance is the larger of 1e-7 and 15 g.
    path_tol = max(1e-7, 15 * fit.grad_norm)
    for h in sorted(set(cfg["path_h"] + [u_b])):
        s = torch.diag(torch.tensor([1 + h, 1 - h], dtype=torch.float64)).sqrt()
        a_h = s @ a_b
        p_h = s @ p_b @ torch.linalg.inv(s)
        g_h = s @ g_b
        u_h = float(model.planned_action(a_h, p_h, g_h, eta))
        t.add(sec, f"u_h at h={h:.4g} vs (u_B - h)/(1 - u_B h)", eta, u_h, lg2.path_action(u_b, h), tol=path_tol)
        t.add(sec, f"Regret(u_h) at h={h:.4g} vs 2((u_B-h)/(1-u_B h))^2", eta, float(model.task_regret(u_h)), lg2.path_regret(u_b, h), tol=path_tol)
        d_pred = float(model.prediction_loss(a_h, p_h, g_h, eta) - base_pred)
        t.add(sec, f"Delta L_pred at h={h:.4g} vs (eta h/2)(c1 rho1 - c2 rho2)", eta, d_pred,
              lg2.path_prediction_change(eta, h, c1, c2, rho1, rho2), tol=1e-7 * eta)
        d_reg = float(ex.expected_regularizer(model.feature_covariance(a_h), cfg["n"])) - base_reg
        t.add_bool(sec, f"h={h:.4g}: Delta L_pred < 0 and lam Delta Reg > -Delta L_pred", eta, d_pred < 0 and cfg["lam"] * d_reg > -d_pred)
    thr = lg2.path_regret_threshold(u_b)
    h = min(0.99, thr + 0.05)
    t.add_bool(sec, f"Regret(u_h) > Regret(u_B) beyond h = 2u_B/(1+u_B^2) = {thr:.4g} (h={h:.3g})", eta,
               lg2.path_regret(u_b, h) > lg2.path_regret(u_b, 0.0))


def check_3d(t: Table, cfg) -> None:
    q = ex.expected_statistic_minimizer(cfg["n"])
    kappa = cfg["kappa_3d"]
    for j, model in enumerate(two_spectrum_models(0.1), start=1):
        if j not in cfg["models_3d"]:
            continue
        r = torch.diagonal(model.noise_shape).tolist()
        sel = select_rank(r, kappa)
        spectrum = list(sel.spectrum)
        sigma_inv = torch.linalg.inv(model.sigma)
        u_b_lim = float(model.metric_action(sigma_inv))
        sec = f"3-D model {j} (R=diag{tuple(int(x) for x in r)})"
        t.add(sec, f"selected spectrum (closed form, phi_m minimiser m={sel.rank}) = Sigma_{j}", None, spectrum, torch.diagonal(model.sigma), tol=1e-12)
        for eta in cfg["etas_3d"]:
            fb = _fit(model, eta, 1.0, cfg)
            ub = float(fb.action(model))
            t.add(f"{sec} isotropic", "K / q -> I", eta, fb.gram(model) / q, torch.eye(3))
            t.add(f"{sec} isotropic", "u_B -> -g'S^-1 d / g'S^-1 g = 1/3", eta, ub, u_b_lim)
            t.add(f"{sec} isotropic", "Regret(u_B) -> 2/9", eta, float(model.task_regret(ub)), float(model.task_regret(u_b_lim)))
            ft = _fit(model, eta, kappa, cfg)
            ut = float(ft.action(model))
            t.add(f"{sec} kappa={kappa:g}", "sorted target variances -> selected spectrum", eta, sorted(ft.variances.tolist(), reverse=True), spectrum)
            t.add(f"{sec} kappa={kappa:g}", "L = O^T Lambda O -> Sigma_j (state-whitened target)", eta, ft.target_geometry(model), model.sigma)
            t.add(f"{sec} kappa={kappa:g}", "K / q -> Sigma_j", eta, ft.gram(model) / q, model.sigma)
            t.add(f"{sec} kappa={kappa:g}", "A^T A / q -> I", eta, ft.metric() / q, torch.eye(3))
            t.add(f"{sec} kappa={kappa:g}", "u_T -> 0", eta, ut, 0.0)
            t.add(f"{sec} kappa={kappa:g}", "Regret(u_T) -> 0", eta, float(model.task_regret(ut)), 0.0, order=2)


def check_adam(t: Table, cfg) -> None:
    model = lg2.specialization(cfg["delta"], *cfg["rho"], cfg["tau2"])
    eta = cfg["adam_eta"]
    ref = _fit(model, eta, 1.0, cfg, optimizer="lbfgsb")
    fit = _fit(model, eta, 1.0, cfg, optimizer="adam", max_iter=cfg["adam_steps"])
    t.add("cross-check", f"projected Adam ({cfg['adam_steps']} steps) K vs L-BFGS-B K, isotropic 2-D", eta,
          fit.gram(model), ref.gram(model), tol=1e-5)


def write_outputs(t: Table, cfg, runtime: float) -> tuple[Path, Path, str]:
    out = Path(cfg["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    lines = [
        "| section | quantity | eta | computed | closed form | abs error | tol | ok |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in t.rows:
        eta = "" if r.eta is None else f"{r.eta:g}"
        lines.append(f"| {r.section} | {r.quantity} | {eta} | {_fmt(r.computed)} | {_fmt(r.closed_form)} | {r.error:.2e} | {r.tol:.1e} | {'yes' if r.passed else 'NO'} |")
    n_pass = sum(r.passed for r in t.rows)
    summary = f"{n_pass}/{len(t.rows)} checks passed in {runtime:.1f} s (optimizer {cfg['optimizer']}, N={cfg['n']}, lambda={cfg['lam']})"
    md = "# theory_check: computed vs closed form\n\n" + summary + "\n\n" + "\n".join(lines) + "\n"
    md_path, json_path = out / "theory_check.md", out / "theory_check.json"
    atomic_write_text(md_path, md)
    payload = {"config": cfg, "runtime_s": runtime, "all_passed": n_pass == len(t.rows), "rows": [asdict(r) for r in t.rows]}
    atomic_write_json(json_path, payload, indent=1)
    return md_path, json_path, md


@hydra.main(config_path="configs", config_name="theory_check", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    """Run every check of recipes/configs/theory_check.yaml; returns the JSON payload."""
    cfg = OmegaConf.to_container(cfg, resolve=True)
    check_booleans(cfg, ["adam_check"])  # adam_check=no is the string "no": true in Python
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    t0 = time.perf_counter()
    t = Table(cfg["tol_factor"])
    check_expected(t, cfg)
    ctx = check_2d(t, cfg)
    check_path(t, cfg, ctx)
    check_3d(t, cfg)
    if cfg["adam_check"]:
        check_adam(t, cfg)
    sections = {r.section for r in t.rows}
    t.add_orders({s for s in sections if s.endswith("(first order)")}, 2.0)
    t.add_orders({s for s in sections if s.startswith(("2-D", "3-D")) and not s.endswith("(first order)")}, 1.0)
    md_path, json_path, md = write_outputs(t, cfg, time.perf_counter() - t0)
    print(md)
    print(f"wrote {md_path} and {json_path}")
    return json.loads(json_path.read_text())


if __name__ == "__main__":
    main()
