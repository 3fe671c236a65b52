"""Urban Driver (nuplan-devkit's open-loop imitation model).

Reference: ``nuplan_benchmark.md`` §5 (``urban_driver_open_loop_model{,_utils}.py`` and its YAML). Everything
is expressed in the **ego rear-axle frame** at the current time (x forward, y left, headings relative).

Modules: :mod:`.config` (polyline types, feature and network configs, presets), :mod:`.features` (inputs from
a planner input or a scenario), :mod:`.model` (the network), :mod:`.loss` (imitation loss, metrics),
:mod:`.checkpoint` (save / load), :mod:`.planner` (the registered planners), :mod:`.train` (datasets and the
training loop); ``python -m gcpgp_opt.predict.urban_driver`` is the command line (:mod:`.__main__`).
"""
