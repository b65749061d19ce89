"""Studies: many seeded training runs of several arms, run on Ray Tune and judged with rliable.

`spec` (arms x seeds, validated) and `studydir` (the study directory: layout, lock, engine.json,
the trials with their resolved configs) and `reuse` (copying finished trials in with ``--reuse``)
need neither; `engine` needs Ray Tune; `stats` and the
report's parts (`collect`, `claims`, `figures`, `markdown`, `report`) need rliable
(``pip install 'uav-marl[study]'``).
"""
