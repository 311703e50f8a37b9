# calibration.yaml: a multi-position calibration on a level bench in Trondheim, Norway (high
# latitude, so the Earth rate is mostly vertical).
# Rotation axes are body axes (x forward, y right, z down), angles follow the right-hand rule.
# Six positions first, each held 30 s, with the body axis that points down after each rotation:
#   z down (start) -> x 180: z up -> x 90: y up -> x 180: y down -> z 90: x down -> z 180: x up
# then back to level (y -90: z down) and 90/180 deg rotations about z, y and x from level.
# Rotations at 30 deg/s with the default 0.5 s ramp: 90 deg takes 3.5 s, 180 deg 6.5 s.
# Total duration: 14 holds of 30 s + 9 rotations of 90 deg + 4 of 180 deg = 420 + 31.5 + 26
# = 477.5 s.
description: "Six-position calibration plus rotations about each body axis, 30 s holds."
vehicle: static
imu_rate_hz: 100
initial:
  lat_deg: 63.4305
  lon_deg: 10.3951
  alt_m: 60
  heading_deg: 0
segments:
  - hold: {duration_s: 30}                             # 1: z down (level)
  - rotate: {axis: x, angle_deg: 180, rate_dps: 30}
  - hold: {duration_s: 30}                             # 2: z up (upside down)
  - rotate: {axis: x, angle_deg: 90, rate_dps: 30}
  - hold: {duration_s: 30}                             # 3: y up
  - rotate: {axis: x, angle_deg: 180, rate_dps: 30}
  - hold: {duration_s: 30}                             # 4: y down
  - rotate: {axis: z, angle_deg: 90, rate_dps: 30}
  - hold: {duration_s: 30}                             # 5: x down (nose down)
  - rotate: {axis: z, angle_deg: 180, rate_dps: 30}
  - hold: {duration_s: 30}                             # 6: x up (nose up)
  - rotate: {axis: y, angle_deg: -90, rate_dps: 30}
  - hold: {duration_s: 30}                             # level again, z down
  - rotate: {axis: z, angle_deg: 90, rate_dps: 30}     # heading +90
  - hold: {duration_s: 30}
  - rotate: {axis: z, angle_deg: 90, rate_dps: 30}     # heading +180
  - hold: {duration_s: 30}
  - rotate: {axis: z, angle_deg: -180, rate_dps: 30}   # heading back to 0
  - hold: {duration_s: 30}
  - rotate: {axis: y, angle_deg: 90, rate_dps: 30}     # pitch up: x up
  - hold: {duration_s: 30}
  - rotate: {axis: y, angle_deg: -90, rate_dps: 30}    # level
  - hold: {duration_s: 30}
  - rotate: {axis: x, angle_deg: 90, rate_dps: 30}     # roll right: y down
  - hold: {duration_s: 30}
  - rotate: {axis: x, angle_deg: -90, rate_dps: 30}    # level
  - hold: {duration_s: 30}
