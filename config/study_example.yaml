# A small design study (about half a minute on two cores):
#   piezo-bench sweep config/study_example.yaml --out runs/study_example
#   piezo-bench sweep --summary runs/study_example
#
# Every key below is optional except what makes the cells; an axis is any option of
# `piezo-bench run`, written as in the report's config (road_class, speed_kmh, load_kohm,
# duration_s, frame_size, circuit, storage_uf, gamma, ...), or stack.<name> for Table 5's
# parameters (mass_kg, damping_n_s_per_m, stiffness_n_per_m, capacitance_f,
# coupling_n_per_v), on top of stack_params: FILE (e.g. what `identify --out` wrote).
name: study_example
seed: 2026                 # the Monte Carlo draws' seed: the same seed, the same draws
scenario: road             # road or utm (several scenarios: `parts:`, see config/paper.yaml)
fixed:                     # shared by every cell
  duration_s: 20.0
grid:                      # every combination is run
  road_class: [B, C, D]
  speed_kmh: [30.0, 50.0, 80.0]
  circuit: [resistive, bridge]
  seed: [1, 2]             # road noise; the summary takes statistics over seeds
random:                    # Monte Carlo: `samples` draws, the same ones in every grid cell
  samples: 3
  axes:
    stack.coupling_n_per_v: {distribution: normal, mean: 10.698, std: 0.3}         # T, +-3 %
    stack.capacitance_f: {distribution: log-normal, median: 3.2e-6, sigma: 0.05}   # C, +-5 %
# outputs: [measured.P_ele_W, measured.eta_NP, circuit.P_into_storage_W]   # default: the whole report
