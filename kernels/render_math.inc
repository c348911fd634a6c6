/* Per-ray math of the preview ray-marcher: one orthographic ray per pixel walks
 * a uniform grid of cells (3D DDA, Amanatides & Woo) whose rows list the field terms that
 * can be non-zero there (server/preview/trace.cpp builds it), skips cells that cannot hold
 * the surface, marches the others with a conservative step, refines the first crossing
 * and shades it. Scalar float, written in the C99 / OpenCL C overlap: it compiles into
 * kernels/render.cl and into C++ (server/preview/trace.cpp) as the host reference the
 * device-vs-host tests compare against.
 *
 * Before including: kernels/field.h, the float field math, and
 *   CM_INLINE void render_samples8(const float* o, const float* d, float t0, float dt,
 *       CM_GLOBAL const float* prims, CM_GLOBAL const uint* list, uint b0, uint b1,
 *       uint combine, float band, float* g)
 * writing to g[k] the program output (kernels/field.h: negative inside, the surface at 0)
 * at o + (t0 + k dt) d for k = 0..7 from the terms list[b0, b1) (the device takes the
 * eight samples as one float8, the host one by one), and
 *   CM_INLINE float render_stencil(float px, float py, float pz, float eps, ...same...,
 *       float* g)
 * returning the output at p and its central-difference gradient in g[0..2] (as
 * flow_stencil in kernels/flow.cl).
 *
 * Empty space: an empty cell holds its chessboard distance k to the nearest cell with a
 * row; the ray leaves the whole block of cells within k - 1 of it in one jump.
 *
 * The march (all distances along the ray, in world units):
 *   g(t) the output on the ray from the current cell's terms (exactly the program's output
 *   inside the cell: every term not listed is 0 there, or >= band for a min-combined
 *   program, which the kernel's clamp at band then hides). L = lip[row] bounds |grad g| in
 *   the cell (trace.cpp documents the bound). From a sample with g > 0 the ball of radius
 *   g / L holds no surface: the interval [t - g/L, t + g/L] inside the cell is clear.
 *   h = CM_R_STEP is the resolution: a gap of at most h between samples is taken as clear
 *   (the surface may be missed only where it is thinner than h along the ray; h is a
 *   fraction of the pixel footprint).
 *   Each evaluation takes 8 samples at spacing delta >= h (the last clear radius, so far
 *   from the surface the lanes are speculative sphere-tracing steps); a sample's gap from
 *   the clear point tc is accepted when it is <= h or covered by the sample's own ball,
 *   else the march restarts at tc. The first sample with g <= 0 within 1.5 h of tc
 *   brackets the hit, refined by two rounds of 9-section (1.5 h / 81) to the midpoint.
 *
 * Shading: the unit gradient n of the output at the hit (central differences), Lambert
 * + ambient + Blinn specular for one directional light; with CM_R_SHADOW a second march
 * from just off the surface towards the light leaves a lit hit with ambient only when it
 * meets the surface.
 *
 * Parameters: the float array rp, indexed by CM_R_* below. Output: rgb (0..255 floats,
 * not yet rounded), the shading normal (impostor normal atlases), the hit's ray parameter t (the distance from the pixel's ray origin
 * along the unit direction; CM_R_MISS where the ray found no surface) and the return
 * value: the number of 8-sample evaluations, bit 31 set when the ray hit. */
#ifndef CAMBIUM_KERNELS_RENDER_MATH_INC
#define CAMBIUM_KERNELS_RENDER_MATH_INC

#define CM_R_ORIGIN 0   /* 3: ray origin of pixel (0, 0)'s centre */
#define CM_R_DX 3       /* 3: origin step per pixel to the right */
#define CM_R_DY 6       /* 3: origin step per pixel down */
#define CM_R_DIR 9      /* 3: ray direction (unit) */
#define CM_R_GRID 12    /* 3: the grid's low corner */
#define CM_R_CELL 15    /* cell edge */
#define CM_R_DIMS 16    /* 3: cells along x, y, z */
#define CM_R_STEP 19    /* h: resolution of the march */
#define CM_R_EPS 20     /* central-difference step of the normal */
#define CM_R_LIGHT 21   /* 3: unit vector towards the light */
#define CM_R_HALF 24    /* 3: Blinn half vector */
#define CM_R_BASE 27    /* 3: surface colour, 0..255 */
#define CM_R_BG 30      /* 3: background colour, 0..255 */
#define CM_R_AMBIENT 33
#define CM_R_SPECULAR 34
#define CM_R_SHININESS 35
#define CM_R_BAND 36    /* min-combined: the clamp of the distance */
#define CM_R_COMBINE 37 /* CM_COMBINE_* as a float */
#define CM_R_MAXEVAL 38 /* cap on 8-sample evaluations per ray */
#define CM_R_SHADOW 39  /* 1: cast a shadow ray towards the light from each lit hit */
#define CM_R_NPARAMS 40

#define CM_R_HIT 0x80000000u
/* render_pixel's ray parameter for a ray that found no surface (finite, above any t) */
#define CM_R_MISS 3.0e38f
/* cells[]: a row, or CM_R_EMPTY | k for an empty cell whose chessboard distance to the
 * nearest cell with a row is k (all cells within k - 1 of it on every axis are empty) */
#define CM_R_EMPTY 0x80000000u

#ifdef __OPENCL_VERSION__
#define cm_powr powr
#define cm_floor floor
#else
static inline float cm_powr(float x, float y) { return std::pow(x, y); }
static inline float cm_floor(float x) { return std::floor(x); }
#endif

/* Two rounds of 9-section of [a, b] (the surface crossed inside, g(b) <= 0): the hit t. */
CM_INLINE float render_refine(const float* o, const float* d, float a, float b, CM_GLOBAL const float* prims,
                              CM_GLOBAL const uint* list, uint b0, uint b1, uint combine, float band)
{
    float g[8];
    for (int r = 0; r < 2; ++r) {
        const float dt = (b - a) * (1.0f / 9.0f);
        render_samples8(o, d, a + dt, dt, prims, list, b0, b1, combine, band, g);
        int k = 0;
        while (k < 8 && g[k] > 0.0f) ++k;
        const float na = a + (float)k * dt;
        if (k < 8) b = a + (float)(k + 1) * dt;
        a = na;
    }
    return 0.5f * (a + b);
}

/* March the ray o + t d (t >= 0) through the grid: 1 and the hit's t and row on a hit, else
 * 0; *evals counts the 8-sample evaluations (stops at CM_R_MAXEVAL). */
CM_INLINE int render_march(const float* o, const float* d, CM_GLOBAL const float* rp, CM_GLOBAL const float* prims,
                           CM_GLOBAL const uint* begin, CM_GLOBAL const uint* list, CM_GLOBAL const uint* cells,
                           CM_GLOBAL const float* lip, float* thit, uint* rowhit, uint* evals)
{
    float inv[3], tmax[3], tdel[3];
    int ix[3], st[3], n[3];
    const float c = rp[CM_R_CELL], h = rp[CM_R_STEP], band = rp[CM_R_BAND];
    const uint combine = (uint)rp[CM_R_COMBINE];
    const uint maxeval = (uint)rp[CM_R_MAXEVAL];
    for (int k = 0; k < 3; ++k) n[k] = (int)rp[CM_R_DIMS + k];
    /* slab test against the grid's box */
    float t0 = 0.0f, t1 = 1e30f;
    for (int k = 0; k < 3; ++k) {
        const float lo = rp[CM_R_GRID + k], hi = lo + (float)n[k] * c;
        if (cm_fabs(d[k]) < 1e-12f) {
            if (o[k] < lo || o[k] > hi) return 0;
            inv[k] = 0.0f;
        } else {
            inv[k] = 1.0f / d[k];
            const float ta = (lo - o[k]) * inv[k], tb = (hi - o[k]) * inv[k];
            t0 = cm_fmax(t0, cm_fmin(ta, tb));
            t1 = cm_fmin(t1, cm_fmax(ta, tb));
        }
    }
    if (!(t0 < t1)) return 0;
    for (int k = 0; k < 3; ++k) {
        const float lo = rp[CM_R_GRID + k];
        int i = (int)cm_floor((o[k] + t0 * d[k] - lo) / c);
        i = i < 0 ? 0 : (i > n[k] - 1 ? n[k] - 1 : i);
        ix[k] = i;
        if (inv[k] > 0.0f) {
            st[k] = 1;
            tmax[k] = (lo + (float)(i + 1) * c - o[k]) * inv[k];
            tdel[k] = c * inv[k];
        } else if (inv[k] < 0.0f) {
            st[k] = -1;
            tmax[k] = (lo + (float)i * c - o[k]) * inv[k];
            tdel[k] = -c * inv[k];
        } else {
            st[k] = 0;
            tmax[k] = 1e30f;
            tdel[k] = 1e30f;
        }
    }
    float tl = t0, tc = t0; /* last sample with g > 0; clear up to tc */
    float tin = t0;         /* entry of the current cell */
    float g[8];
    for (;;) {
        int a = 0;
        if (tmax[1] < tmax[a]) a = 1;
        if (tmax[2] < tmax[a]) a = 2;
        const float tout = cm_fmin(tmax[a], t1);
        const uint cv = cells[(uint)ix[0] + (uint)n[0] * ((uint)ix[1] + (uint)n[1] * (uint)ix[2])];
        const int skip = (cv & CM_R_EMPTY) ? (int)(cv & 0xFFFFu) : 0;
        if (skip > 1) {
            /* every cell within skip - 1 of this one (per axis) is empty: leave that block */
            float te = 1e30f;
            int ea = 0;
            for (int q = 0; q < 3; ++q) {
                if (st[q] == 0) continue;
                const float b = rp[CM_R_GRID + q] + (float)(st[q] > 0 ? ix[q] + skip : ix[q] - skip + 1) * c;
                const float tq = (b - o[q]) * inv[q];
                if (tq < te) {
                    te = tq;
                    ea = q;
                }
            }
            te = cm_fmax(te, tin);
            if (te >= t1) return 0;
            tc = cm_fmax(tc, te);
            tin = te;
            for (int q = 0; q < 3; ++q) {
                int i = ix[q] + st[q] * skip;
                if (q != ea) {
                    i = (int)cm_floor((o[q] + te * d[q] - rp[CM_R_GRID + q]) / c);
                    i = i < ix[q] - skip + 1 ? ix[q] - skip + 1 : (i > ix[q] + skip - 1 ? ix[q] + skip - 1 : i);
                }
                if (i < 0 || i >= n[q]) return 0;
                ix[q] = i;
                const float lo = rp[CM_R_GRID + q];
                tmax[q] = st[q] > 0 ? (lo + (float)(i + 1) * c - o[q]) * inv[q]
                                    : (st[q] < 0 ? (lo + (float)i * c - o[q]) * inv[q] : 1e30f);
            }
            continue;
        }
        const uint row = (cv & CM_R_EMPTY) ? 0u : cv;
        if (row != 0u && tout > tin) {
            const uint b0 = begin[row], b1 = begin[row + 1];
            const float L = lip[row];
            float t = cm_fmax(tin, tc);
            float delta = h;
            while (t < tout) {
                if (*evals >= maxeval) return 0;
                const float dl = cm_fmin(delta, cm_fmax(h, (tout - t) * (1.0f / 7.0f)));
                render_samples8(o, d, t, dl, prims, list, b0, b1, combine, band, g);
                ++*evals;
                int restart = 0;
                for (int k = 0; k < 8; ++k) {
                    const float tk = t + (float)k * dl;
                    if (k > 0 && tk > tout) break;
                    if (g[k] <= 0.0f) {
                        if (tk - tc <= 1.5f * h) {
                            *thit = render_refine(o, d, cm_fmin(tc, tk), tk, prims, list, b0, b1, combine, band);
                            *rowhit = row;
                            return 1;
                        }
                        restart = 2; /* crossed too far from tc: resample at h */
                        break;
                    }
                    const float s = g[k] / L;
                    /* lanes at most h apart (dl == h) leave no gap over h from the
                     * last accepted one: never a restart (computed in float, tk - tc
                     * can round above h, and a sample whose clear radius is below
                     * tc's rounding then restarts at the same tc for ever) */
                    if (dl > h && tk - tc > h && tk - s > tc) {
                        restart = 1;
                        break;
                    }
                    tl = tk;
                    tc = cm_fmax(tc, cm_fmin(tk + s, tout));
                }
                if (restart) {
                    /* from the clear point, lanes spaced by the last clear radius (h after
                     * a crossing, so that it is bracketed within 1.5 h next time) */
                    delta = restart == 2 ? h : cm_fmax(h, tc - tl);
                    t = tc;
                } else {
                    delta = cm_fmax(h, tc - tl);
                    t = cm_fmax(tc, tl + h);
                }
            }
            tc = cm_fmax(tc, tout);
        } else {
            tc = cm_fmax(tc, tout); /* no surface in this cell */
        }
        if (tmax[a] >= t1) return 0;
        ix[a] += st[a];
        if (ix[a] < 0 || ix[a] >= n[a]) return 0;
        tin = tmax[a];
        tmax[a] += tdel[a];
    }
}

/* The ray of pixel (px, py), shaded into rgb, its hit's t in *thit (CM_R_MISS on a miss)
 * and the unit normal the shading used in nrm (world space: the output's normalised
 * gradient, -d where the gradient vanishes; 0, 0, 0 on a miss); returns its evaluations
 * (the shadow ray's included), bit 31 set on a hit. See the header comment. */
CM_INLINE uint render_pixel(uint px, uint py, CM_GLOBAL const float* rp, CM_GLOBAL const float* prims,
                            CM_GLOBAL const uint* begin, CM_GLOBAL const uint* list,
                            CM_GLOBAL const uint* cells, CM_GLOBAL const float* lip, float* rgb, float* thit,
                            float* nrm)
{
    float o[3], d[3];
    for (int k = 0; k < 3; ++k) {
        o[k] = rp[CM_R_ORIGIN + k] + (float)px * rp[CM_R_DX + k] + (float)py * rp[CM_R_DY + k];
        d[k] = rp[CM_R_DIR + k];
        rgb[k] = rp[CM_R_BG + k];
        nrm[k] = 0.0f;
    }
    uint evals = 0, row = 0;
    float th = 0.0f;
    *thit = CM_R_MISS;
    if (!render_march(o, d, rp, prims, begin, list, cells, lip, &th, &row, &evals)) return evals;
    *thit = th;
    const uint combine = (uint)rp[CM_R_COMBINE];
    const float band = rp[CM_R_BAND];
    const float p[3] = {o[0] + th * d[0], o[1] + th * d[1], o[2] + th * d[2]};
    float gr[3];
    render_stencil(p[0], p[1], p[2], rp[CM_R_EPS], prims, list, begin[row], begin[row + 1], combine, band, gr);
    const float gn = cm_sqrt(gr[0] * gr[0] + gr[1] * gr[1] + gr[2] * gr[2]);
    float nv[3] = {-d[0], -d[1], -d[2]};
    if (gn > 1e-30f)
        for (int k = 0; k < 3; ++k) nv[k] = gr[k] / gn;
    for (int k = 0; k < 3; ++k) nrm[k] = nv[k];
    float dif = cm_fmax(nv[0] * rp[CM_R_LIGHT] + nv[1] * rp[CM_R_LIGHT + 1] + nv[2] * rp[CM_R_LIGHT + 2], 0.0f);
    const float sp = cm_fmax(nv[0] * rp[CM_R_HALF] + nv[1] * rp[CM_R_HALF + 1] + nv[2] * rp[CM_R_HALF + 2], 0.0f);
    float spec = 255.0f * rp[CM_R_SPECULAR] * cm_powr(sp, rp[CM_R_SHININESS]);
    if (rp[CM_R_SHADOW] != 0.0f && dif > 0.0f) {
        /* towards the light from just off the surface (2 h along the normal and the light) */
        const float off = 2.0f * rp[CM_R_STEP];
        float so[3], sd[3];
        for (int k = 0; k < 3; ++k) {
            sd[k] = rp[CM_R_LIGHT + k];
            so[k] = p[k] + off * (nv[k] + sd[k]);
        }
        uint srow = 0;
        float st = 0.0f;
        if (render_march(so, sd, rp, prims, begin, list, cells, lip, &st, &srow, &evals)) {
            dif = 0.0f;
            spec = 0.0f;
        }
    }
    const float amb = rp[CM_R_AMBIENT];
    for (int q = 0; q < 3; ++q) rgb[q] = rp[CM_R_BASE + q] * (amb + (1.0f - amb) * dif) + spec;
    return evals | CM_R_HIT;
}

/* A 0..255 float as a byte, the same rounding on the device and the host. */
CM_INLINE uint render_byte(float v) { return (uint)(cm_fmin(cm_fmax(v, 0.0f), 255.0f) + 0.5f); }

#endif
