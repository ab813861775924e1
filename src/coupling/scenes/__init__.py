"""Ready-made scenes that compose geometry and solid (and later fluid) for one experiment.

`coupling.scenes.block_caving`: loose macro-particles discharged through a trapdoor
(seed "Granular flow").
"""
