"""Coupling, simulations, scenes, output and the ``plm`` command line.

``coupling`` composes ``solid`` and ``fluid`` (it is the only package that may import both):
the exchanges of porosity, pore-volume change and pressure tractions (docs/design.md, coupling), the
simulation loop that runs only the physics a scene enables, scene files, result files and the
``plm`` command line (`coupling.cli`). So far it holds the command line (``plm verify``,
``plm bench``) and the embedded scenes.
"""
