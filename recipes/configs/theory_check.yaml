# recipes/theory_check.py: the paper's closed forms checked by optimisation (issue 5, section 2).
# Run: python recipes/theory_check.py [checks=quick] [out_dir=...] [any key below=...]
# checks=quick (configs/checks/quick.yaml): the subset of the tests, three noise scales, one kappa, one
# 3-D model, no Adam cross-check. The configuration lives here only: the recipe reads nothing else.
out_dir: outputs/theory_check
n: 128                  # the statistic's batch size N (LeWM: 128 per time slice)
lam: 1.0                # lambda_B = lambda_T
# 2-D specialisation (App. "Two-dimensional closed-form specialization"): c = (1 + delta) / (1 - delta) = 3
delta: 0.5
rho: [1.0, 2.0]         # R_0 = diag(rho_1, rho_2), rho_1 < rho_2 (Theorem "bounded")
tau2: 0.1
etas_2d: [0.1, 0.03, 0.01, 0.003, 0.001]
kappas_2d: [2.0, 3.0, 9.0, 12.0]   # 1 < kappa < c^2 improves, kappa = c: zero regret, c^2: equal, > c^2 worse
reverse_kappa: 2.0      # rho_1 > rho_2 (App. "Scope"): regret higher than the baseline for every kappa > 1
path_eta: 0.01          # Proposition "path", from the fitted baseline at this eta
path_h: [0.25, 0.75]    # plus h = u_B (zero regret)
# 3-D models (App. "Two training distributions"); max eta ~0.08
etas_3d: [0.03, 0.01, 0.003, 0.001]
kappa_3d: 2.0
models_3d: [1, 2]       # which of the two 3-D models to check
# optimisation
optimizer: lbfgsb       # or adam (projected Adam with GaussianTarget.clip_)
max_iter: 20000
adam_check: true        # an extra projected-Adam fit of the 2-D isotropic model, compared with L-BFGS-B
adam_eta: 0.01
adam_steps: 3000
seed: 0
tol_factor: 10.0        # pass if |computed - limit| <= tol_factor * eta (first-order rows: * eta^2)

defaults:
  - _self_
  - checks: full          # every check as above; checks=quick for the subset of the tests
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: disabled

hydra:
  run:
    dir: .
  output_subdir: null
  sweep:  # -m: multirun.yaml here (hydra's default: ./multirun/); no per-job record (output_subdir: null)
    dir: outputs/theory_check/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: .
  job:
    chdir: false
