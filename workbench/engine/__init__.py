"""engine: renders frames. The renderer and ground truth over workbench.gpu, the methods, plugins,
sessions, the frame loop and its results (plain data). The only layer that imports workbench.gpu."""
