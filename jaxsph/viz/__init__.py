"""Pictures: matplotlib plots and movies, surfaces, OVITO renders, Blender scripts."""
