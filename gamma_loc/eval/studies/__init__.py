"""Studies behind the documented choices: each is ``python -m gamma_loc.eval.studies.NAME``."""
