"""Figures a researcher reads: mid-sagittal sections of model states (sections, figures) and the
tracking plots (plots). Everything in metres in the Badin frame (+x posterior, +y the subject's
right, +z up; the mid-sagittal plane is y = 0); figures label millimetres."""
