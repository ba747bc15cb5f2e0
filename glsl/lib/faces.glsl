#ifndef GLVOL_LIB_FACES
#define GLVOL_LIB_FACES
// Where this pixel's ray crosses a rasterized axis-aligned face (faces.vert),
// in the ray parameter s of lib/camera.glsl, and whether it enters the
// occupied set there (the ray runs against the face's outward normal).

flat in vec3 v_face;

// False if the ray is parallel to the face (it cannot cross it).
bool face_crossing(Ray ray, out float s, out bool entry) {
    int axis = int(v_face.x);
    float d = ray.dir[axis];
    s = 0.0;
    entry = false;
    if (d == 0.0) {
        return false;
    }
    s = (v_face.z - ray.origin[axis]) / d;
    entry = v_face.y * d < 0.0;
    return true;
}

#endif
