"""core: what a scene is made of, with no OpenCL and no rendering: errors, the TOML schema, scenes
(primitives, meshes, materials, user shaders, motion), image sizes and atomic files."""
