/* Per-particle math of the particle flow on the implicit surface (seed 000 section 3,
 * Hart & Baker: a chain of particles constrained to the surface, pushed from the trunk
 * base to the tips). Scalar float, written in the C99 / OpenCL C overlap: it compiles
 * into kernels/flow.cl and into C++ (server/flow/flow_host.hpp) as the host reference that the
 * device-vs-host tests compare against (server/flow/flow.hpp drives it).
 *
 * Before including: kernels/field.h, the field math for float (program_field or
 * program_field_1), and
 *   CM_INLINE float flow_stencil(float px, float py, float pz, float eps,
 *       CM_GLOBAL const float* prims, CM_GLOBAL const uint* list, uint b0, uint b1,
 *       uint combine, float band, float* g)
 * returning the program output (kernels/field.h: negative inside, the surface at 0, as the
 * mesher contours it) at p and, in g[0..2], its gradient by central differences of step
 * eps (the device samples the seven points as one float8, the host one by one).
 *
 * "On the surface" therefore means output 0 for both combine modes: CM_ISO - F = 0 (the
 * summed blobtree, F = iso) and the clamped distance = 0 (the min-combined cone blend).
 *
 * Particle state: position and velocity as 4 floats each (x, y, z, unused); mass 1.
 * Parameters: the float array fp, indexed by CM_FLOW_* below. */
#ifndef CAMBIUM_KERNELS_FLOW_MATH_INC
#define CAMBIUM_KERNELS_FLOW_MATH_INC

#define CM_FLOW_DT 0     /* time step, s (seed 000: 100 steps per second) */
#define CM_FLOW_LINK_K 1 /* spring constant between linked particles (100) */
#define CM_FLOW_LINK_C 2 /* damping between linked particles (1) */
#define CM_FLOW_BEAM_K 3 /* spring constant between a particle and its limb's axis (100) */
#define CM_FLOW_BEAM_C 4 /* damping of that spring (10) */
#define CM_FLOW_EPS 5    /* central-difference step of the gradient */
#define CM_FLOW_BAND 6   /* min-combined: the clamp of the distance; both: largest Newton step */
#define CM_FLOW_ITERS 7  /* Newton projection iterations per step */
#define CM_FLOW_NPARAMS 8

/* Zero-rest-length damped spring pulling particle a (x, v: 4 floats) towards b:
 *   acc += k (xb - xa) + c ((vb - va) . l) l,   l = (xb - xa) / |xb - xa|
 * (the damping acts along the link only, so it damps stretching, not the flow). */
CM_INLINE void flow_spring_acc(CM_GLOBAL const float* xa, CM_GLOBAL const float* va,
                               CM_GLOBAL const float* xb, CM_GLOBAL const float* vb, float k,
                               float c, float* acc)
{
    const float dx = xb[0] - xa[0], dy = xb[1] - xa[1], dz = xb[2] - xa[2];
    const float len = cm_sqrt(dx * dx + dy * dy + dz * dz);
    float damp = 0.0f;
    if (len > 1e-20f) damp = c * ((vb[0] - va[0]) * dx + (vb[1] - va[1]) * dy + (vb[2] - va[2]) * dz) / (len * len);
    acc[0] += k * dx + damp * dx;
    acc[1] += k * dy + damp * dy;
    acc[2] += k * dz + damp * dz;
}

/* The paper's "beam": a zero-rest-length damped spring from the particle (x, v) to the
 * closest point of its limb's skeletal segment S (8 floats: a at [0..2], b at [4..6]),
 * a fixed anchor. Its component along the surface normal is taken up by the surface
 * constraint; what is left steers the particle along its own limb (onto it at a branch
 * point, up a taper). */
CM_INLINE void flow_beam_acc(CM_GLOBAL const float* x, CM_GLOBAL const float* v,
                             CM_GLOBAL const float* S, float k, float c, float* acc)
{
    const float ax = S[4] - S[0], ay = S[5] - S[1], az = S[6] - S[2];
    const float l2 = ax * ax + ay * ay + az * az;
    float t = 0.0f;
    if (l2 > 0.0f) t = cm_clamp(((x[0] - S[0]) * ax + (x[1] - S[1]) * ay + (x[2] - S[2]) * az) / l2, 0.0f, 1.0f);
    const float dx = S[0] + t * ax - x[0], dy = S[1] + t * ay - x[1], dz = S[2] + t * az - x[2];
    const float len = cm_sqrt(dx * dx + dy * dy + dz * dz);
    float damp = 0.0f;
    if (len > 1e-20f) damp = -c * (v[0] * dx + v[1] * dy + v[2] * dz) / (len * len);
    acc[0] += k * dx + damp * dx;
    acc[1] += k * dy + damp * dy;
    acc[2] += k * dz + damp * dz;
}

/* Acceleration of particle i: its links to prev[i] and next[i] (a loop of two has the
 * same neighbour twice: two links; a loop of one links to itself: no force) and its beam
 * to segment segs + 8 seg[i]. */
CM_INLINE void flow_forces_one(uint i, CM_GLOBAL const float* pos, CM_GLOBAL const float* vel,
                               CM_GLOBAL const uint* prev, CM_GLOBAL const uint* next,
                               CM_GLOBAL const uint* seg, CM_GLOBAL const float* segs,
                               CM_GLOBAL const float* fp, float* acc)
{
    acc[0] = 0.0f;
    acc[1] = 0.0f;
    acc[2] = 0.0f;
    const uint p = prev[i], q = next[i];
    if (p != i) flow_spring_acc(pos + 4 * i, vel + 4 * i, pos + 4 * p, vel + 4 * p, fp[CM_FLOW_LINK_K], fp[CM_FLOW_LINK_C], acc);
    if (q != i) flow_spring_acc(pos + 4 * i, vel + 4 * i, pos + 4 * q, vel + 4 * q, fp[CM_FLOW_LINK_K], fp[CM_FLOW_LINK_C], acc);
    flow_beam_acc(pos + 4 * i, vel + 4 * i, segs + 8 * (size_t)seg[i], fp[CM_FLOW_BEAM_K], fp[CM_FLOW_BEAM_C], acc);
}

/* Newton step towards output 0 along the gradient (Witkin & Heckbert's constraint in the
 * form of a projection): x -= f g / |g|^2, the step capped at `cap` so that a point where
 * the field is flat (beyond a min-combined band) does not jump away. */
CM_INLINE void flow_newton_step(float* x, float f, const float* g, float cap)
{
    const float g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
    if (!(g2 > 1e-30f)) return;
    float s = f / g2;
    const float len = cm_fabs(s) * cm_sqrt(g2);
    if (len > cap) s *= cap / len;
    x[0] -= s * g[0];
    x[1] -= s * g[1];
    x[2] -= s * g[2];
}

/* Projects x onto the surface with `iters` Newton steps; returns the output at the result
 * (its residual) and the gradient there in g. */
CM_INLINE float flow_project_point(float* x, CM_GLOBAL const float* prims, CM_GLOBAL const uint* list,
                                   uint b0, uint b1, uint combine, CM_GLOBAL const float* fp, float* g)
{
    const float eps = fp[CM_FLOW_EPS], band = fp[CM_FLOW_BAND];
    const int iters = (int)fp[CM_FLOW_ITERS];
    float f = flow_stencil(x[0], x[1], x[2], eps, prims, list, b0, b1, combine, band, g);
    for (int it = 0; it < iters; ++it) {
        flow_newton_step(x, f, g, band);
        f = flow_stencil(x[0], x[1], x[2], eps, prims, list, b0, b1, combine, band, g);
    }
    return f;
}

/* One semi-implicit Euler step of a particle constrained to the surface:
 *   f0, g0 = output and gradient at x (f0 is returned: the drift the previous step's
 *            projection left)
 *   v += acc dt, then v loses its component along g0 (the velocity constraint)
 *   x += v dt, then `iters` Newton steps back onto the surface (the position constraint).
 * x, v: 3 floats in and out; *gnorm = |g0| (f0 / |g0| is the drift as a distance). */
CM_INLINE float flow_integrate_point(float* x, float* v, const float* acc, CM_GLOBAL const float* prims,
                                     CM_GLOBAL const uint* list, uint b0, uint b1, uint combine,
                                     CM_GLOBAL const float* fp, float* gnorm)
{
    const float dt = fp[CM_FLOW_DT], eps = fp[CM_FLOW_EPS], band = fp[CM_FLOW_BAND];
    const int iters = (int)fp[CM_FLOW_ITERS];
    float g[3];
    const float f0 = flow_stencil(x[0], x[1], x[2], eps, prims, list, b0, b1, combine, band, g);
    v[0] += acc[0] * dt;
    v[1] += acc[1] * dt;
    v[2] += acc[2] * dt;
    const float g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
    *gnorm = cm_sqrt(g2);
    if (g2 > 1e-30f) {
        const float vn = (v[0] * g[0] + v[1] * g[1] + v[2] * g[2]) / g2;
        v[0] -= vn * g[0];
        v[1] -= vn * g[1];
        v[2] -= vn * g[2];
    }
    x[0] += v[0] * dt;
    x[1] += v[1] * dt;
    x[2] += v[2] * dt;
    float f = 0.0f;
    for (int it = 0; it < iters; ++it) {
        f = flow_stencil(x[0], x[1], x[2], eps, prims, list, b0, b1, combine, band, g);
        flow_newton_step(x, f, g, band);
    }
    return f0;
}

/* The whole step of particle i: forces from the state at the start of the step (pos, vel,
 * read only), then the constrained integration; writes pos_out, vel_out (4 floats each)
 * and drift (2 floats: the output at the entry position and its gradient's length). rows[i] is the CSR row (begin, list) of terms covering the
 * particle's neighbourhood. */
CM_INLINE void flow_step_one(uint i, CM_GLOBAL const float* prims, CM_GLOBAL const uint* begin,
                             CM_GLOBAL const uint* list, CM_GLOBAL const uint* rows,
                             CM_GLOBAL const float* pos, CM_GLOBAL const float* vel,
                             CM_GLOBAL const uint* prev, CM_GLOBAL const uint* next,
                             CM_GLOBAL const uint* seg, CM_GLOBAL const float* segs, uint combine,
                             CM_GLOBAL const float* fp, CM_GLOBAL float* pos_out,
                             CM_GLOBAL float* vel_out, CM_GLOBAL float* drift)
{
    float acc[3];
    flow_forces_one(i, pos, vel, prev, next, seg, segs, fp, acc);
    float x[3], v[3];
    for (int k = 0; k < 3; ++k) {
        x[k] = pos[4 * i + k];
        v[k] = vel[4 * i + k];
    }
    const uint r = rows[i];
    float gn;
    drift[2 * i] = flow_integrate_point(x, v, acc, prims, list, begin[r], begin[r + 1], combine, fp, &gn);
    drift[2 * i + 1] = gn;
    for (int k = 0; k < 3; ++k) {
        pos_out[4 * i + k] = x[k];
        vel_out[4 * i + k] = v[k];
    }
    pos_out[4 * i + 3] = 0.0f;
    vel_out[4 * i + 3] = 0.0f;
}

#endif
