# route.yaml: a delivery round through the outskirts of Delft, given as waypoints instead of
# segments (docs/motion.md, "waypoints"). From a stop, the car drives through five points given
# as north/east offsets [m] from where the waypoints segment starts; each leg turns toward its
# point within 2 m/s^2 of lateral acceleration, climbs to its height at up to 3 deg, drives
# straight and changes speed so that it arrives at the point's speed_mps (or at time_s).
# The truth passes through every point at its arrival time (to ~1e-8 m).
description: "Waypoint route: five points, a timed leg and a stop at the end (about 5 min)."
vehicle: car
imu_rate_hz: 100
initial:
  lat_deg: 52.0116
  lon_deg: 4.3571
  alt_m: 45
  heading_deg: 0
  speed_mps: 0
segments:
  - hold: {duration_s: 10}
  - waypoints:
      lat_accel_mps2: 2.0
      accel_mps2: 1.5
      jerk_mps3: 1.0
      points:
        - {north_m: 400, east_m: 0, speed_mps: 12}
        - {north_m: 700, east_m: 500, speed_mps: 14}
        - {north_m: 300, east_m: 1100, up_m: 8, speed_mps: 10}
        - {north_m: -200, east_m: 800, time_s: 200}
        - {north_m: 0, east_m: 100, speed_mps: 0}
  - hold: {duration_s: 10}
imu: {grade: automotive}
gnss:
  preset: standalone
  rate_hz: 5
  lever_arm_m: [-0.6, 0.0, -1.3]
