"""The shipped sessions and their scenes, package data (workbench.sessions): found with importlib.resources."""
