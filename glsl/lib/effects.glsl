#ifndef GLVOL_LIB_EFFECTS
#define GLVOL_LIB_EFFECTS
// Effects exist in a program only when the scene calls for them (conditions on the
// feature flags).  The benchmark's uber-shader (UBER = 1) compiles every
// effect in and switches each one with a uniform instead, to measure what
// runtime branches cost; a specialized program never reads these uniforms.

#if UBER
uniform int u_effects;      // bit mask of the EFFECT_* that run
uniform int u_clip_count;   // clip planes in use, <= CLIP_PLANES
#define EFFECT_ON(bit) ((u_effects & (bit)) != 0)
#else
#define EFFECT_ON(bit) true
#endif

#endif
