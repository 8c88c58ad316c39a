/* The paper's search (its Fig. 2: recursive depth-limited search, deepened one level at a time) compiled: the
 * search a developer would write instead of the vectorised one, and the benchmark's peer.  The same model as
 * nao_plan/reference.py, line for line, in double precision; only the pruning differs (BOUND_*).  One scenario at a
 * time, on the calling thread: nao_plan/compiled_iddfs.py spreads a batch over threads (ctypes lets go of the
 * Python lock for the call). */

#include <math.h>
#include <stdint.h>
#include <stddef.h>

#define HA_BALL 1 /* the propositions as bits of a node's state */
#define BALL_DIR 2
#define BALL_TARG 4
#define ANY 2  /* an effect the geometry decides */
#define KEPT (-1) /* a proposition an action leaves as it was (in `pre`: one it does not require) */
#define MAX_DEPTH 32
#define BIG 1000000

enum { BOUND_NONE = 0, BOUND_SIMPLE = 1, BOUND_PROJECT = 2 };

/* The model; nao_plan/compiled_iddfs.py's `_Model` lays out the same fields in the same order. */
typedef struct {
    int32_t actions, rows, samples;           /* A; R rows of sequels (1 without); P samples of a walk's path */
    const double *mean;                       /* [R, A, 3] dx, dy, dtheta in the robot frame at the start */
    const double *duration;                   /* [R, A] s */
    const double *kick;                       /* [R, A, 2] the ball's travel (m) and direction offset (rad) */
    const double *kick_sd;                    /* [R, A] sd of the kick's direction (rad) */
    const double *path;                       /* [R, A, P, 3] poses along each primitive */
    const int32_t *is_kick;                   /* [A] */
    const int32_t *turn_side;                 /* [A] +1 left, -1 right, 0 no turning primitive */
    const int32_t *next_row;                  /* [A] the row of a node the action leads to */
    const int32_t *pre;                       /* [A, 3] required value of HaBall, BallDir, BallTarg; KEPT: none */
    const int32_t *eff;                       /* [A, 3] 0, 1, ANY, or KEPT */
    int32_t turn_towards, aim_target;
    double kick_near, kick_far, kick_half_width, heading, target_radius, goal_probability;
    double robot_radius, ball_radius, ball_clearance, kick_centre, kick_disc;
    double tie_seconds, tie_metres;
    int32_t bound;
    int32_t kick_needs_ball, kick_needs_heading;
    /* BOUND_SIMPLE: the distance beyond the kick's reach over the longest step; the turn over the largest */
    double reach, longest_step, largest_turn;
    /* BOUND_PROJECT: nao_plan/layered/bound.py's actions_to_go and cost_to_go's lookup */
    int32_t time_bound, cone_bound, graphplan_bound, table_bound;
    int32_t vertices;
    const double *step_dual;                  /* [V, 2] */
    int32_t can_move, can_turn;
    double turn_sign, cone_low, cone_high;
    int32_t goal_level[8];
    int32_t table_rows, table_headings, table_cells;
    double table_extent, kick_seconds;
    const int8_t *table_steps;                /* [R, H, X, X] */
    const float *table_seconds;               /* [R, H, X, X] */
} Model;

typedef struct {
    const double *robot, *ball, *target;      /* [3], [2], [2] */
    const double *obstacles;                  /* [K, 3] x, y, radius (radius 0: none) */
    int32_t num_obstacles;
} Scene;

typedef struct {
    double x, y, th, bx, by, elapsed;
    int32_t props, row;
} Node;

typedef struct {
    const Model *m;
    const Scene *sc;
    double ux, uy; /* unit vector from the ball to the target (the ball moves only when kicked) */
    int32_t path[MAX_DEPTH], best_path[MAX_DEPTH];
    int32_t found, best_depth;
    double best_time_key, best_miss_key, best_elapsed, best_miss;
    int64_t nodes;
} Search;

/* Python's (a + pi) % (2 pi) - pi, bit for bit (a floored remainder). */
static double wrap(double a) {
    double w = 2 * M_PI, r = fmod(a + M_PI, w);
    if (r != 0) {
        if (r < 0) r += w;
    } else {
        r = 0.0;
    }
    return r - M_PI;
}

static double turns_mod(double a) { return a - 2 * M_PI * floor(a * (0.5 / M_PI)); }

static int32_t propositions(const Model *m, double x, double y, double th, double bx, double by, const double *t) {
    double c = cos(th), s = sin(th), dx = bx - x, dy = by - y;
    double ahead = c * dx + s * dy, left = -s * dx + c * dy;
    int in_target = hypot(t[0] - bx, t[1] - by) <= m->target_radius;
    int aligned = fabs(wrap(th - atan2(t[1] - by, t[0] - bx))) <= m->heading;
    int ha = m->kick_near <= ahead && ahead <= m->kick_far && fabs(left) <= m->kick_half_width;
    return (ha ? HA_BALL : 0) | ((in_target || aligned) ? BALL_DIR : 0) | (in_target ? BALL_TARG : 0);
}

static double segment_distance(double sx, double sy, double ex, double ey, double px, double py) {
    double dx = ex - sx, dy = ey - sy, d2 = dx * dx + dy * dy;
    double t = ((px - sx) * dx + (py - sy) * dy) / (d2 > 1e-12 ? d2 : 1e-12);
    t = t < 0 ? 0 : t > 1 ? 1 : t;
    return hypot(sx + t * dx - px, sy + t * dy - py);
}

/* The paper's two-way reading: +1 (left) or -1 towards the centre of the disc of kick poses while outside it,
 * towards the kick's direction inside it. */
static int side(const Search *S, const Node *n) {
    const Model *m = S->m;
    const double *t = S->sc->target;
    double gap = hypot(t[0] - n->bx, t[1] - n->by);
    double ux = gap > 0 ? (t[0] - n->bx) / gap : 0.0, uy = gap > 0 ? (t[1] - n->by) / gap : 0.0;
    double kx = n->bx - m->kick_centre * ux - n->x, ky = n->by - m->kick_centre * uy - n->y;
    double wx = kx, wy = ky;
    if (!(hypot(kx, ky) > m->kick_disc)) wx = ux, wy = uy;
    return cos(n->th) * wy - sin(n->th) * wx >= 0 ? 1 : -1;
}

static double goal_probability(const Model *m, double bx, double by, double direction, const double *t, double sd) {
    double dx = t[0] - bx, dy = t[1] - by, d = hypot(dx, dy);
    double ratio = m->target_radius / (d > 1e-9 ? d : 1e-9);
    double half = asin(ratio < 1.0 ? ratio : 1.0);
    double off = wrap(atan2(dy, dx) - direction);
    if (sd == 0) return fabs(off) < half ? 1.0 : fabs(off) == half ? 0.5 : 0.0;
    double scale = 1.0 / (sqrt(2.0) * sd);
    return 0.5 * (erf((half - off) * scale) - erf((-half - off) * scale));
}

/* Where a kick in `direction` over `distance` leaves the ball: where it passes the target if it scores. */
static void kick_ball(const Model *m, double bx, double by, double direction, double distance, const double *t,
                      double sd, double *ox, double *oy) {
    double ux = cos(direction), uy = sin(direction);
    double along = (t[0] - bx) * ux + (t[1] - by) * uy;
    along = along > 0.0 ? along : 0.0;
    along = along < distance ? along : distance;
    double cx = bx + along * ux, cy = by + along * uy;
    if (hypot(cx - t[0], cy - t[1]) <= m->target_radius &&
        goal_probability(m, bx, by, direction, t, sd) >= m->goal_probability) {
        *ox = cx, *oy = cy;
    } else {
        *ox = bx + distance * ux, *oy = by + distance * uy;
    }
}

/* The node after action `a`; 0 where the model forbids it. */
static int successor(const Search *S, const Node *n, int a, Node *out) {
    const Model *m = S->m;
    const Scene *sc = S->sc;
    const int A = m->actions;
    for (int p = 0; p < 3; p++) {
        int need = m->pre[3 * a + p];
        if (need != KEPT && ((n->props >> p) & 1) != need) return 0;
    }
    if (m->turn_towards && m->turn_side[a] != 0 && m->turn_side[a] != side(S, n)) return 0;
    double x = n->x, y = n->y, th = n->th;
    int kick = m->is_kick[a];
    double tx = sc->target[0] - n->bx, ty = sc->target[1] - n->by;
    if (kick && m->aim_target && !(tx == 0.0 && ty == 0.0)) th = atan2(ty, tx); /* the aimed kick's frame */
    double c = cos(th), s = sin(th);
    int r = n->row < m->rows - 1 ? n->row : m->rows - 1; /* without sequels: the one row */
    size_t ra = (size_t)r * A + a;
    const double *path = m->path + ra * m->samples * 3;
    double px_prev = x, py_prev = y, gap = INFINITY;
    for (int i = 0; i < m->samples; i++) {
        const double *d = path + 3 * i;
        double px = x + c * d[0] - s * d[1], py = y + s * d[0] + c * d[1];
        for (int k = 0; k < sc->num_obstacles; k++) {
            const double *o = sc->obstacles + 3 * k;
            if (o[2] > 0 && hypot(px - o[0], py - o[1]) <= o[2] + m->robot_radius) return 0;
        }
        double g = segment_distance(px_prev, py_prev, px, py, n->bx, n->by);
        gap = g < gap ? g : gap;
        px_prev = px, py_prev = py;
    }
    if (!kick && m->ball_clearance > 0) { /* the walk keeps off the ball */
        double here = hypot(n->bx - x, n->by - y);
        if (gap < (m->ball_clearance < here ? m->ball_clearance : here)) return 0;
    }
    const double *d = m->mean + 3 * ra;
    out->x = x + c * d[0] - s * d[1];
    out->y = y + s * d[0] + c * d[1];
    out->th = wrap(th + d[2]);
    out->bx = n->bx, out->by = n->by;
    if (kick) {
        kick_ball(m, n->bx, n->by, th + m->kick[2 * ra + 1], m->kick[2 * ra], sc->target, m->kick_sd[ra],
                  &out->bx, &out->by);
        for (int k = 0; k < sc->num_obstacles; k++) {
            const double *o = sc->obstacles + 3 * k;
            if (o[2] > 0 && segment_distance(n->bx, n->by, out->bx, out->by, o[0], o[1]) <= o[2] + m->ball_radius)
                return 0;
        }
    }
    out->props = propositions(m, out->x, out->y, out->th, out->bx, out->by, sc->target);
    for (int p = 0; p < 3; p++) {
        int e = m->eff[3 * a + p];
        int declared = e == KEPT ? (n->props >> p) & 1 : e;
        if (e != ANY && ((out->props >> p) & 1) != declared) return 0;
    }
    out->elapsed = n->elapsed + m->duration[ra];
    out->row = m->next_row[a];
    return 1;
}

/* The simple admissible bound a user writes first: the distance to the ball beyond the kick's reach over the
 * longest step, the turn still needed (the long way round where every primitive turns one way) over the largest
 * turn, and the kick. */
static int simple_bound(const Search *S, const Node *n) {
    const Model *m = S->m;
    double distance = hypot(n->bx - n->x, n->by - n->y) - m->reach;
    distance = (distance > 0 ? distance : 0) * m->kick_needs_ball;
    double error = atan2(S->uy, S->ux) - n->th, turn;
    if (m->turn_sign == 0) {
        turn = fabs(wrap(error)) - m->heading;
    } else {
        double one_way = turns_mod(m->turn_sign * error);
        turn = one_way > 2 * M_PI - m->heading ? 0.0 : one_way - m->heading;
    }
    turn = (turn > 0 ? turn : 0) * m->kick_needs_heading;
    if ((distance > 0 && m->longest_step <= 0) || (turn > 0 && m->largest_turn <= 0)) return BIG;
    double steps = distance > 0 ? ceil(distance / m->longest_step - 1e-9) : 0;
    double turns = turn > 0 ? ceil(turn / m->largest_turn - 1e-9) : 0;
    return 1 + (int)(steps > turns ? steps : turns);
}

/* The tabulated walks to a kick pose (cost_to_go.lookup): actions, kick included, and seconds. */
static void table_bound(const Search *S, const Node *n, int *steps, double *seconds) {
    const Model *m = S->m;
    double dx = n->x - n->bx, dy = n->y - n->by, c = cos(n->th), s = sin(n->th);
    double u = dx * S->ux + dy * S->uy, v = -dx * S->uy + dy * S->ux;
    double phi = atan2(s * S->ux - c * S->uy, c * S->ux + s * S->uy);
    int X = m->table_cells, H = m->table_headings;
    double inv_cell = X / (2 * m->table_extent);
    int i = (int)floor((u + m->table_extent) * inv_cell), j = (int)floor((v + m->table_extent) * inv_cell);
    int k = (int)floor((phi + M_PI) * (H / (2 * M_PI)));
    k = k < 0 ? 0 : k > H - 1 ? H - 1 : k;
    int row = n->row < m->table_rows - 1 ? n->row : m->table_rows - 1;
    *steps = 1, *seconds = m->kick_seconds;
    if (i >= 0 && i < X && j >= 0 && j < X) {
        size_t flat = (((size_t)row * H + k) * X + i) * X + j;
        *steps += m->table_steps[flat];
        *seconds += m->table_seconds[flat];
    }
}

/* nao_plan/layered/bound.py's actions_to_go in double precision (exact atan2: its slack covers the planner's
 * approximation, so the bound is no higher than the planner's by more than rounding). */
static int project_bound(const Search *S, const Node *n, double *seconds) {
    const Model *m = S->m;
    const double eps = 1e-4;
    double c = cos(n->th), s = sin(n->th), ux = S->ux, uy = S->uy;
    int h = 0;
    *seconds = 0.0;
    if (m->time_bound) {
        double kx = n->bx - m->kick_centre * ux, ky = n->by - m->kick_centre * uy;
        double dx = kx - n->x, dy = ky - n->y, gap = hypot(dx, dy);
        double distance = gap - m->kick_disc - eps;
        distance = (distance > 0 ? distance : 0) * m->kick_needs_ball;
        double error = atan2(c * uy - s * ux, c * ux + s * uy);
        double two_way = fabs(error) - m->heading - eps;
        two_way = two_way > 0 ? two_way : 0;
        double one_way = turns_mod(m->turn_sign * error);
        int wrapped = one_way > 2 * M_PI - m->heading;
        double low = wrapped ? 0.0 : (one_way - m->heading > 0 ? one_way - m->heading : 0.0);
        double high = wrapped ? one_way + m->heading - 2 * M_PI : one_way + m->heading;
        double later = wrapped ? one_way - m->heading : one_way - m->heading + 2 * M_PI;
        double bearing = turns_mod(m->turn_sign * atan2(c * dy - s * dx, c * dx + s * dy));
        double seen = gap * gap - m->kick_disc * m->kick_disc;
        double half_angle = atan2(m->kick_disc, sqrt(seen > 0 ? seen : 0)) + eps;
        double start = m->cone_low - half_angle, width = high + m->cone_high + half_angle - start;
        int reachable = distance == 0 || width >= M_PI || turns_mod(bearing - start) <= width ||
                        !m->kick_needs_ball || !m->cone_bound;
        double one_way_turn = (reachable ? low : later) - eps;
        one_way_turn = one_way_turn > 0 ? one_way_turn : 0;
        double turn = (m->turn_sign == 0 ? two_way : one_way_turn) * m->kick_needs_heading;
        double lp = 0;
        for (int v = 0; v < m->vertices; v++) {
            double value = m->step_dual[2 * v] * distance + m->step_dual[2 * v + 1] * turn;
            lp = value > lp ? value : lp;
        }
        int stuck = (distance > 0 && !m->can_move) || (turn > 0 && !m->can_turn);
        h = stuck ? BIG : (int)ceil(lp) + 1;
    }
    if (m->table_bound) {
        int steps;
        table_bound(S, n, &steps, seconds);
        h = steps > h ? steps : h;
    }
    if (m->graphplan_bound) {
        int level = m->goal_level[2 * ((n->props & BALL_DIR) != 0) + ((n->props & HA_BALL) != 0)];
        h = level > h ? level : h;
    }
    return h;
}

/* DEPTH-LIMITED-SEARCH: the best goal exactly `limit` actions below `n` (the shallower ones were searched). */
static void depth_limited(Search *S, const Node *n, int depth, int limit) {
    const Model *m = S->m;
    S->nodes++;
    const double *t = S->sc->target;
    if (n->props & BALL_TARG) {
        /* The search's tie-break: time, then miss, at its resolution (rounded half to even, as Python's round). */
        double miss = hypot(n->bx - t[0], n->by - t[1]);
        double time_key = nearbyint(n->elapsed / m->tie_seconds), miss_key = nearbyint(miss / m->tie_metres);
        if (!S->found || time_key < S->best_time_key ||
            (time_key == S->best_time_key && miss_key < S->best_miss_key)) {
            S->found = 1, S->best_depth = depth, S->best_time_key = time_key, S->best_miss_key = miss_key;
            S->best_elapsed = n->elapsed, S->best_miss = miss;
            for (int i = 0; i < depth; i++) S->best_path[i] = S->path[i];
        }
        return;
    }
    if (depth == limit) return;
    if (m->bound == BOUND_SIMPLE && depth + simple_bound(S, n) > limit) return;
    if (m->bound == BOUND_PROJECT) {
        double seconds;
        if (depth + project_bound(S, n, &seconds) > limit) return;
        /* Branch and bound on time: what cannot beat the goal found already at this depth is dropped. */
        if (S->found && nearbyint((n->elapsed + seconds) / m->tie_seconds) > S->best_time_key) return;
    }
    Node next;
    for (int a = 0; a < m->actions; a++) {
        if (!successor(S, n, a, &next)) continue;
        S->path[depth] = a;
        depth_limited(S, &next, depth + 1, limit);
    }
}

/* ITERATIVE-DEEPENING-SEARCH for scenarios [first, last) of a batch: limits 0, 1, ..., max_depth.  Outputs per
 * scenario: found, depth (the limit if none), duration and miss (inf if none), actions [max_depth] (-1 beyond the
 * plan), nodes visited over all the limits. */
int plan_range(const Model *m, int32_t first, int32_t last, const double *robot, const double *ball,
               const double *target, const double *obstacles, int32_t num_obstacles, const int32_t *start_row,
               int32_t max_depth, int32_t *found, int32_t *depth, double *duration, double *miss, int32_t *actions,
               int64_t *nodes) {
    if (max_depth < 0 || max_depth > MAX_DEPTH) return 1;
    for (int32_t b = first; b < last; b++) {
        Scene sc = {robot + 3 * b, ball + 2 * b, target + 2 * b, obstacles + (size_t)3 * num_obstacles * b,
                    num_obstacles};
        Search S = {0};
        S.m = m, S.sc = &sc;
        double gx = sc.target[0] - sc.ball[0], gy = sc.target[1] - sc.ball[1], gap = hypot(gx, gy);
        S.ux = gap > 0 ? gx / gap : 0.0, S.uy = gap > 0 ? gy / gap : 0.0;
        Node root = {sc.robot[0], sc.robot[1], wrap(sc.robot[2]), sc.ball[0], sc.ball[1], 0.0, 0, start_row[b]};
        root.props = propositions(m, root.x, root.y, root.th, root.bx, root.by, sc.target);
        for (int limit = 0; limit <= max_depth && !S.found; limit++) depth_limited(&S, &root, 0, limit);
        found[b] = S.found;
        depth[b] = S.found ? S.best_depth : max_depth;
        duration[b] = S.found ? S.best_elapsed : INFINITY;
        miss[b] = S.found ? S.best_miss : INFINITY;
        for (int i = 0; i < max_depth; i++)
            actions[(size_t)b * max_depth + i] = S.found && i < S.best_depth ? S.best_path[i] : -1;
        nodes[b] = S.nodes;
    }
    return 0;
}
