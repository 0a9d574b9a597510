/* The terrain's piecewise-linear profile and the friction along it, for the engines' compiled steps
 * (mujoco_step.c, pybullet_step.c): biped_slide/sim/terrain.py's Terrain._segment and FrictionAlong
 * operation for operation, so that C and Python give the same bits. */
#ifndef BS_TERRAIN_FRICTION_H
#define BS_TERRAIN_FRICTION_H

#include <math.h>

#include "bs_native_layout.h"

/* Terrain._segment: the piece of the last of the n vertices xs at or before x (bisect_right), the end pieces
 * continued. */
static int bs_piece(const double *xs, int n, double x) {
    int lo = 0, hi = n;
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (x < xs[mid])
            hi = mid;
        else
            lo = mid + 1;
    }
    int k = lo - 1, last = n - 2;
    return k < 0 ? 0 : (k > last ? last : k);
}

/* The friction along the ground (Friction.on(terrain), FrictionAlong.__call__): mu = mean + amplitude
 * sin(2 pi s / wavelength + phase), s the arc length at x (Terrain.arc_length); bs_friction_along is
 * declared in the generated bs_native_layout.h (sim/native.py's FRICTION_ALONG). */
static double bs_friction_at(const bs_friction_along *f, double x) {
    int k = bs_piece(f->x, f->n, x);
    double s = f->s[k] + (x - f->x[k]) * f->h[k];
    return f->mean + f->amplitude * sin(2.0 * 3.141592653589793 * s / f->wavelength + f->phase);
}

#endif
