"""FMI 2.0 co-simulation both ways (doc/fmi.md): our models as FMUs that other tools import, and the
FMU importer the fmu_node steps a supplier's FMU with.

- plants.py: what each FMU steps (the models of one node, or the truck) at the model's own step;
- slave.py: the FMU's Python side (pythonfmu's Fmi2Slave); loader.c: the FMU's binary, in front of
  pythonfmu's library (libpython, error statuses); plants.py, slave.py and models/ go into every FMU;
- variables.py: each FMU's variables (names as on the topics, units, ranges, the parameter table);
  description.py: its modelDescription.xml; build.py: `intarder fmu build` (reproducible);
- info.py: reading any FMU (`intarder fmu info`, the checks of a file given as an FMU);
- importer.py: stepping any FMI 2.0 co-simulation FMU through fmpy; mapping.py: the YAML mapping of
  topic fields to an FMU's inputs and outputs (the fmu_node's);
- bench.py: the doStep cost of each FMU (`intarder bench fmu`); cli.py: `intarder fmu build|list|info`.

May import: models/, topics, bounds, units, paths, bags/units.py (the topics' units); never sim/,
runtime/, nodes/ or graph/ (the fmu_node uses this folder, not the other way). What goes into an FMU
(plants.py, slave.py) imports models/ and numpy only.
"""
