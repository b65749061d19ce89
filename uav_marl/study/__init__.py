"""Studies: many seeded training runs of several arms, run on Ray Tune and judged with rliable.

`spec` (arms x seeds, validated) needs neither; `engine` needs Ray Tune, `stats` and `report`
need rliable (``pip install 'uav-marl[study]'``).
"""
