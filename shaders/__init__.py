"""OpenCL C sources, package data (workbench.shaders): every program is built with -I on this folder."""
