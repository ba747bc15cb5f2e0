// Mode iso: not implemented yet (issue: isosurface ray casting).
#error "mode iso is not implemented in this build"
