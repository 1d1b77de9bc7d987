# Curvature-force model of the ribbon: k = a F^2 + b F + c (k in 1/m, F in N).
# Produced by needle-calibrate (needle_planner/calibrate.py) on 2026-12-13:
#   needle-calibrate config/calibration_data_synthetic.csv -o config/calibration.yaml
# a least-squares fit to 41 samples of config/calibration_data_synthetic.csv, valid only on the
# fitted force range [0, 10] N (never extrapolated).
# Bending radius at max_force: 20.1 mm.
# fit: standard uncertainties of a, b, c (sqrt of the covariance diagonal, scaled by the
# residual variance); residuals (measured - fitted) in 1/m.
# EXAMPLE VALUES, NOT A DEVICE CALIBRATION (the data file says it is synthetic). Replace this file
# with the output of needle-calibrate on force/curvature data measured on the device before
# any use on hardware.
example: true
source: |-
  data: config/calibration_data_synthetic.csv
  synthetic: generated, NOT measured on a device; for examples and tests only.
  k = 0.2 F^2 + 3.0 F + 0.0 (k in 1/m, F in N) plus Gaussian noise, sigma 0.5 1/m;
  forces numpy.linspace(0, 10, 41) N, noise numpy.random.default_rng(20240611).normal(0, 0.5, 41);
  curvatures rounded to 1e-4 1/m. Regenerate with needle_planner.calibrate.write_synthetic_csv.
a: 0.1861189630562289  # 1/(m N^2)
b: 3.150764027974295  # 1/(m N)
c: -0.4153814844826226  # 1/m
force_range: [0.0, 10.0]  # N, the fit covers these
max_force: 10.0  # N, never commanded above
fit:
  uncertainties: {a: 0.008531427220502302, b: 0.0882446144485522, c: 0.19074764565414506}
  residual_rms: 0.41122397382999915
  residual_max: 0.94595562508961
  r_squared: 0.9992385539576446
  samples: 41
  fitted_on: '2026-12-13'
  data_file: calibration_data_synthetic.csv
