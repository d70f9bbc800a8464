"""frankmj: subject-specific MuJoCo models of the human upper airway (FRANK template, Tang 2017)."""

__version__ = "0.1.0"
