# static.yaml: an IMU standing still for one hour (3600 s) on a slightly tilted bench in Boulder,
# Colorado. Good for Allan-variance style noise studies, bias estimation and alignment tests:
# the truth is constant, so all the ideal IMU measures is gravity and Earth rotation.
description: "One hour at rest, tilted and turned (heading 37, pitch 2.5, roll -1.5 deg)."
vehicle: static
imu_rate_hz: 100
initial:
  lat_deg: 40.0150
  lon_deg: -105.2705
  alt_m: 1655
  heading_deg: 37
  pitch_deg: 2.5
  roll_deg: -1.5
segments:
  - hold: {duration_s: 3600}
