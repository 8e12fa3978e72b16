"""The stiff stage: seeded families of stiff and extreme rays (``families``), the measurement of entrants
on them (``measure``, as data in ``stability``) and their calibrated limits (``thresholds``)."""
