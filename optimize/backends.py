"""The names of the evaluators' backends (`optimize.evaluators.make_evaluator` builds them), in
a module of their own: the command line lists them without importing NumPy and the simulator
(which made `musclegait optimize --help` take 0.45 s)."""

BACKENDS = ("serial", "process", "ray")
