# Tognon et al. Table I's load attitude (roll 0, pitch pi/8, yaw pi/7) held 1 m above the
# floor, for flights from the floor: with t_L < 0 the load turns over to the mirrored
# equilibrium X- (Theorem 3), p_L + 2 R_L ^L b_1, 0.33 m lower than the desired pose: at
# Table I's height (0.2 m) that is below the floor, here it hangs at 0.67 m.
duration: 40.0
targets:
  - {t: 0.0, position: [0.3, 0.3, 1.0], euler_zyx: [0.0, 0.3926990817, 0.4487989505]}
