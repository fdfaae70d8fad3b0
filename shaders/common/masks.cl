// masks.cl -- lane masks (common/lanes.cl's comparisons: -1 = on in vectors, 1 in scalars) and their
// bits (bit l = lane l), with vector operations: the lane-by-lane loops these replace cost ~8 scalar
// operations per mask. LANES_ALL: every lane's bit. (Not in lanes.cl, which the ground truth's
// shaders include: a change here rebuilds no ground truth.)

#ifndef MASKS_CL
#define MASKS_CL

#include "common/lanes.cl"

#define LANES_ALL ((1u << LANES) - 1u)
#if LANES == 8
#define LANE_BITS ((int8)(1, 2, 4, 8, 16, 32, 64, 128))
LANE_INLINE uint mask_bitsL(int8 m) {
    int8 b = m & LANE_BITS;
    int4 c = b.lo | b.hi;
    int2 d = c.lo | c.hi;
    return (uint)(d.x | d.y);
}
LANE_INLINE int8 bits_maskL(uint bits) { return ((int8)((int)bits) & LANE_BITS) != 0; }
#else
LANE_INLINE uint mask_bitsL(int m) { return m ? 1u : 0u; }
LANE_INLINE int bits_maskL(uint bits) { return (int)(bits & 1u); }
#endif

#endif  // MASKS_CL
