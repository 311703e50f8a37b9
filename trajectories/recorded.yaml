# recorded.yaml: a recorded trajectory instead of segments (docs/motion.md, "Recorded
# trajectories"). recorded_drive.csv, beside this file, is a 52 s drive in Turin logged at 10 Hz
# by a reference system: time [s], latitude and longitude [deg], ellipsoidal height [m], in the
# logger's own column names and without attitude. imusim fits a quintic smoothing spline through
# the samples (the fitted spline is the truth), derives the car's attitude from the path (yaw
# along the track, pitch along the slope) and runs the IMU at 100 Hz along it.
# The CSV is written by docs/examples/make_recorded_csv.py.
description: "A 52 s drive recorded at 10 Hz (CSV, degrees), fitted and flown at 100 Hz."
vehicle: car
imu_rate_hz: 100
trajectory:
  file: recorded_drive.csv          # relative to this profile's folder
  format: csv
  columns: {t: time_s, lat: latitude_deg, lon: longitude_deg, alt: height_m}
  angle_unit: deg
  time_unit: s
  position_noise_m: 0.0001          # above the rounding of the log (steps of 1e-9 deg, ~0.1 mm)
imu: {grade: automotive}
