# Curvature-force model of the ribbon: k = a F^2 + b F + c (k in 1/m, F in N).
# EXAMPLE VALUES, NOT A DEVICE CALIBRATION: chosen to be plausible for a ribbon with a 20 mm
# minimum bending radius at 10 N (k(10 N) = 50 1/m). Replace with the output of needle-calibrate
# fitted to force/curvature data measured on the device before any use on hardware.
example: true
source: "example values, not measured on a device"
a: 0.2          # 1/(m N^2)
b: 3.0          # 1/(m N)
c: 0.0          # 1/m
force_range: [0.0, 10.0]   # N, forces the fit covers
max_force: 10.0            # N, never commanded above
