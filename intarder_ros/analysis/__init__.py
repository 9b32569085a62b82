"""Analyses of runs as tools (thesis ch. 3 and 6.2).

- :mod:`.frf`: summing-node open-loop frequency response of the Bremsomatic
  loop (thesis 6.2, Fig. 6.6-6.8), stability margins, limit cycle and the
  speed phase plane (Fig. 6.9);
- :mod:`.fit`: parameter identification with Nelder-Mead (thesis 3.5,
  eq. 3.2) on recorded data, through :mod:`intarder_ros.sim.openloop`;
- :mod:`.report`: a one-page Markdown report of a run folder;
- :mod:`.cli`: the `intarder frf | fit | report` and `intarder bench frf`
  commands.

May import: sim/, models/, bags/ (readers) and the base modules (units, paths, yamlfile, bounds).
"""
