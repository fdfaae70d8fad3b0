"""The desktop workbench (SPEC §8): model (model.py) apart from the VTK views (views.py)."""
