/* The kinematic cycle's rays and footprint checks in C: a floor for bench/c_floor.py to time,
 * not part of the simulator (which computes them with pybullet's rayTestBatch and numpy).
 *
 * Rectangles are rows (cx, cy, hx, hy, cos yaw, sin yaw): centre, half extents, orientation.
 * A pose is (x, y, yaw); the robot frame has x forward.
 */
#include <math.h>

/* The footprint's two bumper halves (front, rear), 6 vertices each, counter-clockwise, and
 * per edge its outward unit normal and the half's extent along it (lo, hi). */
static double vx[2][6], vy[2][6], nx[2][6], ny[2][6], lo[2][6], hi[2][6];

/* halves: 2 x 6 x 2 vertices (x, y), as sim.kinematics.FOOTPRINT_HALVES. */
void setup_footprint(const double *halves)
{
    for (int h = 0; h < 2; h++) {
        for (int k = 0; k < 6; k++) {
            vx[h][k] = halves[(h * 6 + k) * 2];
            vy[h][k] = halves[(h * 6 + k) * 2 + 1];
        }
        for (int k = 0; k < 6; k++) {
            int j = (k + 1) % 6;
            double ex = vx[h][j] - vx[h][k], ey = vy[h][j] - vy[h][k];
            double norm = sqrt(ex * ex + ey * ey);
            nx[h][k] = ey / norm;
            ny[h][k] = -ex / norm;
            double a = INFINITY, b = -INFINITY;
            for (int v = 0; v < 6; v++) {
                double d = vx[h][v] * nx[h][k] + vy[h][v] * ny[h][k];
                a = d < a ? d : a;
                b = d > b ? d : b;
            }
            lo[h][k] = a;
            hi[h][k] = b;
        }
    }
}

/* The first hit along the segment from (sx, sy) by (dx, dy), as a fraction of it, against
 * every rectangle (slab test); 1 if none. From inside a rectangle: where it leaves it (a
 * triangle mesh's ray test hits the inner face). */
static double ray_fraction(double sx, double sy, double dx, double dy, int m, const double *rect)
{
    double best = 1.0;
    for (int j = 0; j < m; j++) {
        const double *q = rect + 6 * j;
        double c = q[4], s = q[5], ox = sx - q[0], oy = sy - q[1];
        double p[2] = {c * ox + s * oy, c * oy - s * ox};
        double u[2] = {c * dx + s * dy, c * dy - s * dx};
        double half[2] = {q[2], q[3]};
        double enter = -INFINITY, leave = INFINITY;
        int miss = 0;
        for (int a = 0; a < 2 && !miss; a++) {
            if (u[a] == 0.0) {
                miss = fabs(p[a]) > half[a];
                continue;
            }
            double t1 = (-half[a] - p[a]) / u[a], t2 = (half[a] - p[a]) / u[a];
            if (t1 > t2) {
                double t = t1;
                t1 = t2;
                t2 = t;
            }
            enter = t1 > enter ? t1 : enter;
            leave = t2 < leave ? t2 : leave;
            miss = enter > leave;
        }
        if (miss)
            continue;
        double t = enter >= 0.0 ? enter : leave;
        if (t >= 0.0 && t < best)
            best = t;
    }
    return best;
}

/* Signed separation of bumper half h of a robot at (x, y) with heading (c, s) from a
 * rectangle: the largest gap between their projections on any edge normal of either
 * polygon (separating-axis theorem; negative: they overlap). */
static double separation(int h, double x, double y, double c, double s, const double *q)
{
    double ox = q[0] - x, oy = q[1] - y;
    double rx = c * ox + s * oy, ry = c * oy - s * ox; /* its centre in the robot frame */
    double ax = c * q[4] + s * q[5], ay = c * q[5] - s * q[4]; /* its x axis there */
    double sep = -INFINITY;
    for (int k = 0; k < 6; k++) {
        double centre = rx * nx[h][k] + ry * ny[h][k];
        double radius = q[2] * fabs(ax * nx[h][k] + ay * ny[h][k])
                        + q[3] * fabs(ax * ny[h][k] - ay * nx[h][k]);
        double below = centre - radius - hi[h][k], above = lo[h][k] - centre - radius;
        double gap = below > above ? below : above;
        sep = gap > sep ? gap : sep;
    }
    double axes[2][2] = {{ax, ay}, {-ay, ax}};
    for (int a = 0; a < 2; a++) {
        double ux = axes[a][0], uy = axes[a][1], e = q[2 + a];
        double mid = rx * ux + ry * uy, pmin = INFINITY, pmax = -INFINITY;
        for (int v = 0; v < 6; v++) {
            double d = vx[h][v] * ux + vy[h][v] * uy;
            pmin = d < pmin ? d : pmin;
            pmax = d > pmax ? d : pmax;
        }
        double below = pmin - (mid + e), above = (mid - e) - pmax;
        double gap = below > above ? below : above;
        sep = gap > sep ? gap : sep;
    }
    return sep;
}

/* One control cycle of n robots.
 *
 * poses: n x q x 3, each robot's q substep end poses (the last one: where the cycle ends).
 * Rays: rays x 4 (start x, y, end x, y) in the robot frame, tested at the last pose against
 * the mr rectangles ray_rects; frac (n x rays) gets each ray's hit fraction.
 * Footprint: at each of the q poses, both halves against the mf rectangles foot_rects whose
 * distance from the robot's centre is at most reach; sep (n x 2) gets each half's least
 * separation over the poses (INFINITY if no rectangle was within reach). */
void cycle(int n, int q, const double *poses, int rays, const double *ray_local, int mr,
           const double *ray_rects, int mf, const double *foot_rects, double reach,
           double *frac, double *sep)
{
    for (int i = 0; i < n; i++) {
        double least[2] = {INFINITY, INFINITY};
        for (int t = 0; t < q; t++) {
            const double *pose = poses + (i * q + t) * 3;
            double x = pose[0], y = pose[1], c = cos(pose[2]), s = sin(pose[2]);
            for (int j = 0; j < mf; j++) {
                const double *r = foot_rects + 6 * j;
                double dx = x - r[0], dy = y - r[1];
                double lx = fabs(r[4] * dx + r[5] * dy) - r[2];
                double ly = fabs(r[4] * dy - r[5] * dx) - r[3];
                lx = lx > 0.0 ? lx : 0.0;
                ly = ly > 0.0 ? ly : 0.0;
                if (lx * lx + ly * ly > reach * reach)
                    continue;
                for (int h = 0; h < 2; h++) {
                    double d = separation(h, x, y, c, s, r);
                    least[h] = d < least[h] ? d : least[h];
                }
            }
            if (t < q - 1)
                continue;
            for (int k = 0; k < rays; k++) {
                const double *l = ray_local + 4 * k;
                double sx = x + c * l[0] - s * l[1], sy = y + s * l[0] + c * l[1];
                double ex = x + c * l[2] - s * l[3], ey = y + s * l[2] + c * l[3];
                frac[i * rays + k] = ray_fraction(sx, sy, ex - sx, ey - sy, mr, ray_rects);
            }
        }
        sep[2 * i] = least[0];
        sep[2 * i + 1] = least[1];
    }
}
