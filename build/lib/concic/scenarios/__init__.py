"""The shipped scenario files, installed as ``concic.scenarios`` (package data).

``concic scenarios`` lists them; ``concic run NAME`` runs one by name.
"""
