# Tognon et al. Section VI: hold the desired load pose of Table I.
duration: 40.0
targets:
  - {t: 0.0, position: [0.3, 0.3, 0.2], euler_zyx: [0.0, 0.3926990817, 0.4487989505]}  # roll 0, pitch pi/8, yaw pi/7
