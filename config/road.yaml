# Quarter car on an ISO 8608 road (paper section 5): every node's parameters, SI units.
# Floats are written as floats (250.0, not 250): a DOUBLE parameter rejects an integer.
road_generator:
  ros__parameters:
    use_sim_time: true
    sample_rate_hz: 1000.0
    frame_size: 100
    duration_s: 60.0
    profile_file: ""             # CSV with time_s, road_height_m instead of the noise
    road:                        # Table 6 (MODEL.md section 7)
      road_class: C
      s0_m3: 0.0                 # 0 = the class mean
      waviness: 2.0
      speed_m_per_s: 13.888888888888889   # 50 km/h
      cutoff_cycles_per_m: 0.011
      seed: 1

quarter_car:
  ros__parameters:
    use_sim_time: true
    sample_rate_hz: 1000.0
    car:                         # Table 7 (MODEL.md section 6)
      unsprung_mass_kg: 50.0
      sprung_mass_kg: 450.0
      tyre_stiffness_n_per_m: 200000.0
      spring_stiffness_n_per_m: 50000.0
      tyre_damping_n_s_per_m: 1400.0
      strut_damping_n_s_per_m: 5000.0

transducer:
  ros__parameters:
    use_sim_time: true
    sample_rate_hz: 1000.0
    substeps: 1
    driven_by: strut             # the quarter car's strut (/strut/law, /strut/drive); force: /stack/force
    stack:                       # Table 5 (MODEL.md section 1)
      mass_kg: 0.0158
      damping_n_s_per_m: 885.6
      stiffness_n_per_m: 2.596e+8
      capacitance_f: 3.2e-6
      coupling_n_per_v: 10.698
      hysteresis:
        enabled: true
        thresholds_v: [0.094, 0.213, 0.584]   # r_j [V]
        slopes_f: [1.2e-6, 0.8e-6, 2.3e-6]    # w_j [F]

harvester:
  ros__parameters:
    use_sim_time: true
    sample_rate_hz: 1000.0
    load:
      resistance_ohm: 51430.0    # lab set: 51430.0, 97780.0, 143800.0
    # the harvesting circuit, MODEL.md section 8 (resistive: the resistor above)
    circuit: resistive         # resistive | bridge | sshi_parallel | sshi_series | sece
    dc_load: resistor          # battery (held at battery_v) | resistor (dc_load_ohm) | sensor
    storage_f: 0.0001          # storage capacitor C_s [F], > 0
    initial_storage_v: 0.0     # V_s at t = 0 [V], >= 0
    battery_v: 0.0             # the battery's voltage [V], > 0 with dc_load battery, else 0
    dc_load_ohm: 100000.0      # R_dc [Ohm], > 0
    sensor_on_v: 3.0           # the sensor node wakes at V_s >= V_on [V]
    sensor_burst_j: 0.0001     # E_burst per wake [J], below C_s V_on^2 / 2
    sensor_quiescent_a: 2.0e-6 # I_q [A], >= 0
    diode_drop_v: 0.2          # V_D per diode [V], >= 0
    diode_resistance_ohm: 1.0  # R_on per diode [Ohm], > 0
    gamma: 0.75                # SSHI inversion factor, in [0, 1)
    inversion_inductance_h: 0.047  # L_inv [H], > 0 (SSHI and SECE)
    conversion_efficiency: 0.8 # SECE's eta_c, in (0, 1]
    min_swing_n: 0.0           # the switching peak detector's hysteresis [N], >= 0

daq:
  ros__parameters:
    use_sim_time: true
    sample_rate_hz: 1000.0
    daq:                         # dSpace MicroLabBox (MODEL.md section 4)
      adc_bits: 16
      adc_range_v: 10.0
      force_range_n: 25000.0
      stroke_range_m: 0.002
      voltage_gain: 1.0
      shunt_ohm: 100.0
      sense_gain: 50.0
      filter_order: 3
      filter_cutoff_hz: 100.0
      noise_v: 0.0
      seed: 0

efficiency_monitor:
  ros__parameters:
    use_sim_time: true
    period_s: 0.0                # stochastic excitation: eta_NP
