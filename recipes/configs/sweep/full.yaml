# @package _global_
# toy_separation.py sweep=full (the default): the paper's sweep, the values of toy_separation.yaml unchanged.
