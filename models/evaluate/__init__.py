"""`dlord evaluate`: the paper's measurements on a cache (protocol.py), their numbers (metrics.py), the judges that
recognise content and class (judges.py: learned; neighbours.py: the nearest real clip), the model under test
(model.py), report.md / report.json (report.py) and the PNGs (plots.py)."""
from dlord.models.evaluate.protocol import evaluate
from dlord.models.evaluate.report import headline

__all__ = ["evaluate", "headline"]
