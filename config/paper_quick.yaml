# `piezo-bench paper --quick`: config/paper.yaml with fewer cycles, seeds and seconds.
name: paper_quick
parts:
  step:                      # Tables 1 and 2: 10 s per cycle (5 s loaded, 5 s free)
    scenario: utm
    fixed: {waveform: step, cycles: 2}
    grid:
      force_kn: [0.5, 0.75, 1.0]
      load_kohm: [51.43, 97.78, 143.8]
  sine:                      # Tables 3 and 4 at 51.43 kOhm; the maps also 1.25 and 1.5 kN
    scenario: utm
    fixed: {waveform: sine, cycles: 5}
    grid:
      frequency_hz: [1.0, 2.0, 3.0, 4.0, 5.0]
      force_kn: [0.5, 0.75, 1.0, 1.25, 1.5]
  road:                      # Table 8: classes A-E at 50 km/h, the mean over seeds
    scenario: road
    fixed: {duration_s: 30.0, speed_kmh: 50.0}
    grid:
      road_class: [A, B, C, D, E]
      seed: [1, 2]
