"""MJCF models of concic's vehicles, installed as ``concic.models`` (package data).

One folder per model (``scene.xml`` including the vehicle), composed from ``parts/``
by ``concic.plants.mujoco.compose``. Read them with ``concic.resources.models_dir()``.
"""
