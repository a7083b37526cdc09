# Tognon et al. Section VI: transport with the smooth master input (19) (t_f =
# controller.admittance.transport_time) from the Table I pose to p'_L = (4.5, 4.5, 5) m,
# same attitude. Only the master's pi_A1 moves; the slave follows through the load.
duration: 50.0
targets:
  - {t: 0.0, position: [0.3, 0.3, 0.2], euler_zyx: [0.0, 0.3926990817, 0.4487989505]}
  - {t: 10.0, position: [4.5, 4.5, 5.0]}
