# @package _global_
# theory_check.py checks=full (the default): every check, the values of theory_check.yaml unchanged.
