# @package _global_
# theory_check.py checks=quick: the subset of the tests (about 10 s on one core).
# Later command-line overrides still apply (checks=quick adam_check=true).
etas_2d: [0.01, 0.003, 0.001]
kappas_2d: [3.0]
etas_3d: [0.01]
models_3d: [2]
adam_check: false
path_h: [0.25]
