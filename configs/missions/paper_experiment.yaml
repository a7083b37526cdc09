# P&D Section X: hover, turn the bar 90 degrees, move 1 m in y, then two impulse disturbances.
duration: 120.0
targets:
  - {t: 0.0, position: [0.0, 0.0, 0.4], direction: [0.0, 1.0, 0.0]}
  - {t: 60.0, direction: [1.0, 0.0, 0.0]}
  - {t: 70.0, position: [0.0, 1.0, 0.5]}
disturbances:                      # simulation only: impulses in N s, world frame
  - {t: 90.0, body: bar, impulse: [0.0, 0.4, 0.0]}
  - {t: 100.0, body: uav1, impulse: [0.0, 1.0, 0.0]}
