"""The two-wheeled walker on a slope (paper eq. 1-16) under the braking law tau = -K w."""
