// Scalar math without OpenCL built-in calls, for the per-pixel passes.
//
// On PoCL's CPU device a call to a scalar math built-in (floor, fabs, fmin, clamp, ...) is a
// library call that also keeps LLVM from vectorizing the work-group loop; measured on a
// 16-step loop at 512×384: 76 ms with floor/fabs, 20 ms with these inline forms. Valid for
// |x| < 2^31 (pixel coordinates and colours).

#ifndef FASTMATH_CL
#define FASTMATH_CL

#define FM_INLINE inline __attribute__((always_inline))

FM_INLINE float fm_abs(float x) { return x < 0.0f ? -x : x; }
FM_INLINE float fm_min(float a, float b) { return a < b ? a : b; }
FM_INLINE float fm_max(float a, float b) { return a > b ? a : b; }
FM_INLINE float fm_clamp(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }
FM_INLINE float fm_floor(float x) { float t = (float)(int)x; return t > x ? t - 1.0f : t; }
FM_INLINE int fm_imin(int a, int b) { return a < b ? a : b; }
FM_INLINE int fm_imax(int a, int b) { return a > b ? a : b; }
FM_INLINE int fm_iclamp(int x, int lo, int hi) { return x < lo ? lo : (x > hi ? hi : x); }

#endif
