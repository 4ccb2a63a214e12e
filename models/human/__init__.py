"""Human (user) models: the force F [N] a user pushes the walker with, along its heading.

- :mod:`.paper` -- the paper's open-loop user F = f_m (1 + ripple sin(2 pi f t)).
- :mod:`.speed` -- a closed-loop user who pushes to keep a preferred speed (PI on the
  speed error, force limited to [0, F_max], first-order muscle lag).
"""
