/* empbench_latent.native: two small compiled kernels of the latent estimator's evaluation path.
 *
 * Plain C against the CPython API and the buffer protocol (no numpy headers). Import it only through
 * empbench_latent.kernels, which checks shapes, allocates the outputs and falls back to numpy when this module is
 * absent; the numpy paths (empbench_latent.kernels' pooling, empbench.maths.channel.gaussian_capacity) define what these
 * compute and are what the tests compare them with.
 *
 * pooled_sums(frames, p, out)
 *     frames: uint8 (B, H, W, C), C-contiguous; out: float32 (B, H/p, W/p, C), C-contiguous, written with the
 *     sums over each p x p cell (integers <= 255 p^2, exact in float32).
 *
 * gaussian_capacity(A, power, noise, out[, shortcut])
 *     A: float32 or float64 (N, m, n), any strides (a view is read in place); out: float64 (N,). For each A_i the capacity in nats of
 *     y = A_i x + e, e ~ N(0, noise I) (noise a VARIANCE), E|x|^2 <= power: the smaller Gram matrix G (A^T A or
 *     A A^T) in float64; with shortcut (the default), where G and nu G / noise - I are positive definite
 *     (Cholesky), nu = (power + tr (G / noise)^-1) / k, every eigen-channel is active and the capacity is
 *     1/2 (k ln nu + ln det (G / noise)); elsewhere the eigenvalues of G (the squared singular values) by cyclic
 *     Jacobi rotations to convergence, clipped at 0, divided by noise, then the closed-form water-filling of
 *     empbench.maths.channel.waterfill. Returns False (out meaningless) if A holds NaN or inf.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* ---------------------------------------------------------------------------------------------- buffers */

static int get_buffer(PyObject *obj, Py_buffer *view, int writable, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s buffer (e.g. np.ascontiguousarray)", name,
                     writable ? " writable" : "");
        return -1;
    }
    return 0;
}

/* the buffer's single format character ('B', 'f', 'd'), ignoring a native byte-order prefix; 0 if other */
static char format_char(const Py_buffer *view) {
    const char *f = view->format ? view->format : "B";
    if (f[0] == '@' || f[0] == '=') f++;
    return (f[0] != '\0' && f[1] == '\0') ? f[0] : 0;
}

/* ------------------------------------------------------------------------------------------ pooled sums */

/* One output row per step: acc[x] = the sum of its p input rows (uint16: p^2 255 <= 65,280 for p <= 16), then
 * win[x] = sum_{dj < p} acc[x + dj c] (a window of p pixels, same channel: contiguous, so it vectorises), of which
 * every p-th pixel is a cell. Inlined with constant p and c for the common cases so the loops unroll. */
static inline __attribute__((always_inline)) void pool_rows_impl(const uint8_t *restrict src, float *restrict dst,
                                                                 Py_ssize_t rows, Py_ssize_t w, Py_ssize_t c,
                                                                 int p, uint16_t *restrict acc,
                                                                 uint16_t *restrict win) {
    const Py_ssize_t wc = w * c, wo = w / p, span = (w - p + 1) * c;
    for (Py_ssize_t r = 0; r < rows; r++) {
        const uint8_t *restrict in = src + r * p * wc;
        for (Py_ssize_t x = 0; x < wc; x++) acc[x] = in[x];
        for (int di = 1; di < p; di++) {
            const uint8_t *restrict row = in + di * wc;
            for (Py_ssize_t x = 0; x < wc; x++) acc[x] = (uint16_t)(acc[x] + row[x]);
        }
        for (Py_ssize_t x = 0; x < span; x++) win[x] = acc[x];
        for (int dj = 1; dj < p; dj++)
            for (Py_ssize_t x = 0; x < span; x++) win[x] = (uint16_t)(win[x] + acc[x + dj * c]);
        float *restrict out = dst + r * wo * c;
        for (Py_ssize_t j = 0; j < wo; j++)
            for (Py_ssize_t k = 0; k < c; k++) out[j * c + k] = (float)win[j * p * c + k];
    }
}

/* the specialisations, not inlined into their caller, so that their restrict pointers hold (inlined, gcc kept
 * only the scalar loops behind its runtime alias checks: 3-4x slower); an AVX2 clone is picked at load time where
 * the CPU has it (about 1.8x faster than SSE2 on this machine's) */
#define POOL_SPECIAL(NAME, C, P)                                                                              \
    static __attribute__((noinline, target_clones("avx2", "default"))) void NAME(const uint8_t *restrict src, float *restrict dst,               \
                                               Py_ssize_t rows, Py_ssize_t w, Py_ssize_t c, int p,             \
                                               uint16_t *restrict acc, uint16_t *restrict win) {               \
        (void)c, (void)p;                                                                                     \
        pool_rows_impl(src, dst, rows, w, C, P, acc, win);                                                    \
    }
POOL_SPECIAL(pool_4x6, 6, 4) /* two stacked RGB frames pooled 4 x 4 (the cpu-pca preset) */
POOL_SPECIAL(pool_4x3, 3, 4)
POOL_SPECIAL(pool_any, c, p)

static void pool_rows(const uint8_t *src, float *dst, Py_ssize_t rows, Py_ssize_t w, Py_ssize_t c, int p,
                      uint16_t *acc, uint16_t *win) {
    if (p == 4 && c == 6)
        pool_4x6(src, dst, rows, w, c, p, acc, win);
    else if (p == 4 && c == 3)
        pool_4x3(src, dst, rows, w, c, p, acc, win);
    else
        pool_any(src, dst, rows, w, c, p, acc, win);
}

static PyObject *py_pooled_sums(PyObject *self, PyObject *args) {
    PyObject *frames_obj, *out_obj;
    int p;
    (void)self;
    if (!PyArg_ParseTuple(args, "OiO:pooled_sums", &frames_obj, &p, &out_obj)) return NULL;
    if (p < 1 || p > 16) return PyErr_Format(PyExc_ValueError, "pool factor p must be in 1..16; got %d", p);
    Py_buffer in, out;
    if (get_buffer(frames_obj, &in, 0, "frames") < 0) return NULL;
    if (get_buffer(out_obj, &out, 1, "out") < 0) {
        PyBuffer_Release(&in);
        return NULL;
    }
    PyObject *result = NULL;
    if (in.ndim != 4 || format_char(&in) != 'B' || in.itemsize != 1) {
        PyErr_SetString(PyExc_ValueError, "frames must be uint8 of shape (B, H, W, C)");
        goto done;
    }
    Py_ssize_t b = in.shape[0], h = in.shape[1], w = in.shape[2], c = in.shape[3];
    if (h % p || w % p) {
        PyErr_Format(PyExc_ValueError, "frame height %zd and width %zd must be multiples of p = %d", h, w, p);
        goto done;
    }
    if (out.ndim != 4 || format_char(&out) != 'f' || out.itemsize != 4 || out.shape[0] != b ||
        out.shape[1] != h / p || out.shape[2] != w / p || out.shape[3] != c) {
        PyErr_SetString(PyExc_ValueError, "out must be float32 of shape (B, H/p, W/p, C)");
        goto done;
    }
    uint16_t *acc = (uint16_t *)malloc((size_t)(2 * w * c + 1) * sizeof(uint16_t));
    if (!acc) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    pool_rows((const uint8_t *)in.buf, (float *)out.buf, b * (h / p), w, c, p, acc, acc + w * c);
    Py_END_ALLOW_THREADS
    free(acc);
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&in);
    PyBuffer_Release(&out);
    return result;
}

/* ------------------------------------------------------------------------------- Gaussian-channel capacity */

/* The channels are solved LANES at a time, each lane one matrix and every loop below a loop over the lanes (which
 * gcc vectorises): a[e * LANES + l] is entry e of matrix l. Every lane does exactly what the one-matrix algorithm
 * would (a rotation a lane skips leaves its matrix bit-for-bit unchanged), so results do not depend on the batch. */
#define LANES 8
#define MAX_SWEEPS 100
#define FOR_LANES for (int l = 0; l < LANES; l++)
#define VECTORISED __attribute__((noinline, target_clones("avx2", "default")))

/* g[(i k + j) LANES + l], j >= i <- the smaller Gram matrix (A^T A if m >= n, else A A^T) of a (m x n per lane) */
static VECTORISED void gram(const double *restrict a, Py_ssize_t m, Py_ssize_t n, double *restrict g) {
    const Py_ssize_t k = m < n ? m : n;
    for (Py_ssize_t i = 0; i < k; i++)
        for (Py_ssize_t j = i; j < k; j++) {
            double acc[LANES] = {0};
            if (m >= n) {
                for (Py_ssize_t r = 0; r < m; r++) {
                    const double *x = a + (r * n + i) * LANES, *y = a + (r * n + j) * LANES;
                    FOR_LANES acc[l] += x[l] * y[l];
                }
            } else {
                for (Py_ssize_t t = 0; t < n; t++) {
                    const double *x = a + (i * n + t) * LANES, *y = a + (j * n + t) * LANES;
                    FOR_LANES acc[l] += x[l] * y[l];
                }
            }
            double *out = g + (i * k + j) * LANES;
            FOR_LANES out[l] = acc[l];
        }
}

/* x, y <- the rotation (c, s) of the pair (x, y) in Rutishauser's form: x - s (y + tau x), y + s (x - tau y) */
static inline void rotate(double *restrict x, double *restrict y, const double *restrict s,
                          const double *restrict tau) {
    FOR_LANES {
        const double u = x[l], v = y[l];
        x[l] = u - s[l] * (v + u * tau[l]);
        y[l] = v + s[l] * (u - v * tau[l]);
    }
}

/* The eigenvalues of each lane's symmetric k x k matrix g (upper triangle, destroyed) into ev[i LANES + l], by
 * cyclic Jacobi rotations. A lane skips the rotation of (p, q) where |g_pq| <= eps sqrt(|g_pp g_qq|), which moves
 * its eigenvalues by less than their rounding; the sweeps end when no lane rotated in one. */
static VECTORISED void jacobi_eigenvalues(double *restrict g, Py_ssize_t k, double *restrict ev) {
#define G(i, j) (g + ((i) * k + (j)) * LANES)
    double s[LANES], tau[LANES], moved[LANES];
    for (int sweep = 0; sweep < MAX_SWEEPS; sweep++) {
        /* converged: every lane would skip every pair (checked on its own: cheaper than a sweep that rotates
         * nothing) */
        double worst[LANES] = {0}, big = 0.0;
        for (Py_ssize_t p = 0; p < k - 1; p++)
            for (Py_ssize_t q = p + 1; q < k; q++) {
                const double *gpq = G(p, q), *gpp = G(p, p), *gqq = G(q, q);
                FOR_LANES {
                    const double over = gpq[l] * gpq[l] - DBL_EPSILON * DBL_EPSILON * fabs(gpp[l] * gqq[l]);
                    worst[l] = over > worst[l] ? over : worst[l];
                }
            }
        FOR_LANES big = worst[l] > big ? worst[l] : big;
        if (big <= 0.0) break;
        int rotated = 0;
        for (Py_ssize_t p = 0; p < k - 1; p++)
            for (Py_ssize_t q = p + 1; q < k; q++) {
                double *gpq = G(p, q), *gpp = G(p, p), *gqq = G(q, q);
                FOR_LANES {
                    const double apq = gpq[l], app = gpp[l], aqq = gqq[l];
                    /* skip where |g_pq| <= eps sqrt(|g_pp g_qq|) (squared: no sqrt); t = tan of the rotation
                     * angle, the smaller root of t^2 + 2 theta t - 1 = 0 with theta = d / e, d = g_qq - g_pp and
                     * e = 2 g_pq, as e sign(d) / (|d| + sqrt(d^2 + e^2)) (the entries are scaled to at most m in
                     * size, so d^2 + e^2 cannot overflow; where it underflows to 0 the pair is left alone) */
                    const int skip = apq * apq <= DBL_EPSILON * DBL_EPSILON * fabs(app * aqq);
                    const double d = aqq - app, e = 2.0 * apq, h = sqrt(d * d + e * e), den = fabs(d) + h;
                    const double t = (skip || den == 0.0) ? 0.0 : copysign(1.0, d) * e / den;
                    const double r = sqrt(t * t + 1.0);
                    s[l] = t / r;
                    tau[l] = t / (r + 1.0);
                    gpp[l] = app - t * apq;
                    gqq[l] = aqq + t * apq;
                    gpq[l] = 0.0;
                    moved[l] = skip ? 0.0 : 1.0;
                }
                double any = 0.0;
                FOR_LANES any += moved[l];
                if (any == 0.0) continue;
                rotated = 1;
                for (Py_ssize_t r = 0; r < p; r++) rotate(G(r, p), G(r, q), s, tau);
                for (Py_ssize_t r = p + 1; r < q; r++) rotate(G(p, r), G(r, q), s, tau);
                for (Py_ssize_t r = q + 1; r < k; r++) rotate(G(p, r), G(q, r), s, tau);
            }
        if (!rotated) break;
    }
    for (Py_ssize_t i = 0; i < k; i++) {
        const double *d = G(i, i);
        FOR_LANES ev[i * LANES + l] = d[l];
    }
#undef G
}

/* u <- the Cholesky factor U (upper, U^T U = alpha G - beta I) of each lane's symmetric k x k matrix g (upper
 * triangle), dinv[j LANES + l] <- 1 / U_jj; ok[l] <- 0 where that matrix is not positive definite (a pivot <= 0;
 * the lane's factor is then meaningless). */
static VECTORISED void cholesky(const double *restrict g, Py_ssize_t k, const double *restrict alpha, double beta,
                                double *restrict u, double *restrict dinv, double *restrict ok) {
#define AT(x, i, j) ((x) + ((i) * k + (j)) * LANES)
    for (Py_ssize_t j = 0; j < k; j++)
        for (Py_ssize_t c = j; c < k; c++) {
            double acc[LANES];
            const double *gjc = AT(g, j, c), shift = c == j ? beta : 0.0;
            FOR_LANES acc[l] = alpha[l] * gjc[l] - shift;
            for (Py_ssize_t r = 0; r < j; r++) {
                const double *x = AT(u, r, j), *y = AT(u, r, c);
                FOR_LANES acc[l] -= x[l] * y[l];
            }
            double *ujc = AT(u, j, c), *dj = dinv + j * LANES;
            if (c == j) {
                FOR_LANES {
                    const int pos = acc[l] > 0.0;
                    ok[l] = pos ? ok[l] : 0.0;
                    ujc[l] = sqrt(pos ? acc[l] : 1.0);
                    dj[l] = 1.0 / ujc[l];
                }
            } else {
                FOR_LANES ujc[l] = acc[l] * dj[l];
            }
        }
}

/* tr[l] <- trace of G^-1 = |U^-1|_F^2 for each lane's Cholesky factor u (w: workspace for U^-1) */
static VECTORISED void inverse_trace(const double *restrict u, const double *restrict dinv, Py_ssize_t k,
                                     double *restrict w, double *restrict tr) {
    FOR_LANES tr[l] = 0.0;
    for (Py_ssize_t j = 0; j < k; j++) {
        const double *dj = dinv + j * LANES;
        double *wjj = AT(w, j, j);
        FOR_LANES {
            wjj[l] = dj[l];
            tr[l] += dj[l] * dj[l];
        }
        for (Py_ssize_t i = 0; i < j; i++) { /* W_ij = -(sum_{i <= r < j} W_ir U_rj) / U_jj */
            double acc[LANES] = {0};
            for (Py_ssize_t r = i; r < j; r++) {
                const double *x = AT(w, i, r), *y = AT(u, r, j);
                FOR_LANES acc[l] += x[l] * y[l];
            }
            double *wij = AT(w, i, j);
            FOR_LANES {
                wij[l] = -acc[l] * dj[l];
                tr[l] += wij[l] * wij[l];
            }
        }
    }
#undef AT
}

/* empbench.maths.channel.waterfill's closed form for one channel: gains sorted descending, inv_i = 1 / g_i,
 * nu_m = (P + sum_{i<=m} inv_i) / m, the active set the largest m with g_m > 0 and nu_m > inv_m, and
 * C = 1/2 sum_{i<=m} log1p(g_i (nu - inv_i)). g is sorted in place. */
static double waterfill(double *g, Py_ssize_t k, double power) {
    for (Py_ssize_t i = 1; i < k; i++) { /* insertion sort, descending */
        const double v = g[i];
        Py_ssize_t j = i;
        for (; j > 0 && g[j - 1] < v; j--) g[j] = g[j - 1];
        g[j] = v;
    }
    double cum = 0.0, nu = 0.0;
    Py_ssize_t last = -1;
    for (Py_ssize_t i = 0; i < k && g[i] > 0.0; i++) {
        const double inv = 1.0 / g[i];
        cum += inv;
        const double nu_m = (power + cum) / (double)(i + 1);
        if (nu_m > inv) {
            last = i;
            nu = nu_m;
        }
    }
    double cap = 0.0;
    for (Py_ssize_t i = 0; i <= last; i++) {
        const double pi = nu - 1.0 / g[i];
        if (pi > 0.0) cap += log1p(g[i] * pi);
    }
    return 0.5 * cap;
}

/* The batch of matrices: entry (b, i, j) at base + b st[0] + i st[1] + j st[2] (strides in elements, any sign) */
typedef struct {
    const char *base;
    int single; /* float32, else float64 */
    Py_ssize_t st[3];
} Batch;

/* a (m x n per lane) <- lane l of the block: matrix b of the batch, times 2^-shift */
static void load_lane(const Batch *x, Py_ssize_t b, Py_ssize_t m, Py_ssize_t n, int l, int shift, double *a) {
    const double scale = ldexp(1.0, -shift);
    for (Py_ssize_t i = 0; i < m; i++) {
        double *row = a + i * n * LANES + l;
        if (x->single) {
            const float *src = (const float *)x->base + b * x->st[0] + i * x->st[1];
            for (Py_ssize_t j = 0; j < n; j++) row[j * LANES] = (double)src[j * x->st[2]] * scale;
        } else {
            const double *src = (const double *)x->base + b * x->st[0] + i * x->st[1];
            for (Py_ssize_t j = 0; j < n; j++) row[j * LANES] = src[j * x->st[2]] * scale;
        }
    }
}

/* Capacities of the nb matrices at src, LANES at a time; 0 if one holds NaN or inf. Every entry of A is in one
 * diagonal entry of its Gram matrix (a sum of squares), so a diagonal that is not finite means NaN or inf in A, or
 * squares past 1e308: then that lane's A is scanned, and scaled by a power of two (exact) if it is finite. The Gram
 * matrix is then scaled by a power of two so that its largest diagonal entry is in [1/2, 1) (exact, undone on
 * the eigenvalues), so nothing in the rotations can overflow. */
static int capacities(const Batch *src, Py_ssize_t nb, Py_ssize_t m, Py_ssize_t n, double power, double noise,
                      int shortcut, double *res, double *work) {
    const Py_ssize_t k = m < n ? m : n, mn = m * n;
    double *a = work, *g = a + mn * LANES, *ev = g + k * k * LANES, *u = ev + k * LANES, *w = u + k * k * LANES;
    double *dinv = w + k * k * LANES, *dinv2 = dinv + k * LANES;
    for (Py_ssize_t b0 = 0; b0 < nb; b0 += LANES) {
        const int lanes = nb - b0 < LANES ? (int)(nb - b0) : LANES;
        int shift[LANES] = {0}, expo[LANES] = {0}, again = 0;
        for (int l = 0; l < lanes; l++) load_lane(src, b0 + l, m, n, l, 0, a);
        for (int l = lanes; l < LANES; l++) /* padding: a zero channel */
            for (Py_ssize_t e = 0; e < mn; e++) a[e * LANES + l] = 0.0;
        gram(a, m, n, g);
        for (int l = 0; l < lanes; l++)
            for (Py_ssize_t i = 0; i < k; i++)
                if (!(g[(i * k + i) * LANES + l] <= DBL_MAX)) { /* NaN, inf, or squares that overflowed */
                    double big = 0.0;
                    for (Py_ssize_t e = 0; e < mn; e++) {
                        const double v = fabs(a[e * LANES + l]);
                        if (!(v <= DBL_MAX)) return 0;
                        big = v > big ? v : big;
                    }
                    frexp(big, &shift[l]);
                    load_lane(src, b0 + l, m, n, l, shift[l], a);
                    again = 1;
                    break;
                }
        if (again) gram(a, m, n, g); /* the other lanes' sums come out the same */
        for (int l = 0; l < LANES; l++) {
            double big = 0.0;
            for (Py_ssize_t i = 0; i < k; i++) {
                const double v = g[(i * k + i) * LANES + l];
                big = v > big ? v : big;
            }
            if (big > 0.0) frexp(big, &expo[l]);
        }
        double scale[LANES];
        FOR_LANES scale[l] = ldexp(1.0, -expo[l]);
        for (Py_ssize_t e = 0; e < k * k; e++) FOR_LANES g[e * LANES + l] *= scale[l];
        /* the shortcut: where G is positive definite and nu G / N - I is too (nu = (P + tr (G / N)^-1) / k), every
         * eigen-channel is active, and water-filling's capacity is 1/2 (k ln nu + ln det (G / N)) */
        /* G / N = 2^E G_scaled / N, E = expo + 2 shift; the powers of two are applied last (no overflow) */
        double ok[LANES], ok2[LANES], unit[LANES], nu[LANES], alpha[LANES], tr[LANES];
        int need_jacobi = 0;
        FOR_LANES {
            ok[l] = l < lanes && shortcut ? 1.0 : 0.0; /* (power 0 has no active channel: exactly 0 below) */
            unit[l] = 1.0;
        }
        if (shortcut) {
            cholesky(g, k, unit, 0.0, u, dinv, ok);
            inverse_trace(u, dinv, k, w, tr);
            for (int l = 0; l < LANES; l++) {
                const int e = expo[l] + 2 * shift[l];
                nu[l] = (power + ldexp(tr[l] * noise, -e)) / (double)k;
                alpha[l] = ldexp(nu[l] / noise, e);
                ok2[l] = ok[l];
            }
            cholesky(g, k, alpha, 1.0, w, dinv2, ok2);
        }
        for (int l = 0; l < lanes; l++) {
            if (shortcut && ok2[l] != 0.0) {
                double logdet = 0.0; /* ln det G_scaled = 2 sum ln U_jj */
                for (Py_ssize_t j = 0; j < k; j++) logdet += log(u[(j * k + j) * LANES + l]);
                const double log_scale = (expo[l] + 2 * shift[l]) * M_LN2 - log(noise);
                const double cap = 0.5 * ((double)k * (log(nu[l]) + log_scale) + 2.0 * logdet);
                res[b0 + l] = cap > 0.0 ? cap : 0.0; /* (only rounding could make it negative) */
            } else {
                need_jacobi = 1;
            }
        }
        if (!need_jacobi) continue;
        jacobi_eigenvalues(g, k, ev);
        for (int l = 0; l < lanes; l++) {
            if (shortcut && ok2[l] != 0.0) continue;
            double *gains = u; /* spent */
            for (Py_ssize_t i = 0; i < k; i++) {
                const double v = ev[i * LANES + l];
                gains[i] = v > 0.0 ? ldexp(v / noise, expo[l] + 2 * shift[l]) : 0.0;
            }
            res[b0 + l] = waterfill(gains, k, power);
        }
    }
    return 1;
}

static PyObject *py_gaussian_capacity(PyObject *self, PyObject *args) {
    PyObject *a_obj, *out_obj;
    double power, noise;
    int shortcut = 1; /* no shortcut at power 0 (no channel is active) */
    (void)self;
    if (!PyArg_ParseTuple(args, "OddO|p:gaussian_capacity", &a_obj, &power, &noise, &out_obj, &shortcut))
        return NULL;
    if (!(power >= 0.0) || !isfinite(power))
        return PyErr_Format(PyExc_ValueError, "power must be finite and >= 0; got %R", PyTuple_GET_ITEM(args, 1));
    if (!(noise > 0.0) || !isfinite(noise))
        return PyErr_Format(PyExc_ValueError, "noise (a variance) must be finite and > 0; got %R",
                            PyTuple_GET_ITEM(args, 2));
    Py_buffer in, out;
    if (PyObject_GetBuffer(a_obj, &in, PyBUF_STRIDES | PyBUF_FORMAT) < 0) return NULL; /* any strides */
    if (get_buffer(out_obj, &out, 1, "out") < 0) {
        PyBuffer_Release(&in);
        return NULL;
    }
    PyObject *result = NULL;
    const char fa = format_char(&in);
    if (in.ndim != 3 || !((fa == 'f' && in.itemsize == 4) || (fa == 'd' && in.itemsize == 8))) {
        PyErr_SetString(PyExc_ValueError, "A must be float32 or float64 of shape (N, m, n)");
        goto done;
    }
    const Py_ssize_t nb = in.shape[0], m = in.shape[1], n = in.shape[2], k = m < n ? m : n;
    if (out.ndim != 1 || format_char(&out) != 'd' || out.itemsize != 8 || out.shape[0] != nb) {
        PyErr_SetString(PyExc_ValueError, "out must be float64 of shape (N,)");
        goto done;
    }
    Batch batch = {(const char *)in.buf, fa == 'f', {0, 0, 0}};
    for (int d = 0; d < 3; d++) {
        if (in.strides[d] % in.itemsize) {
            PyErr_SetString(PyExc_ValueError, "A's strides must be multiples of its item size");
            goto done;
        }
        batch.st[d] = in.strides[d] / in.itemsize;
    }
    if (k == 0) {
        memset(out.buf, 0, (size_t)nb * sizeof(double));
        result = Py_NewRef(Py_True);
        goto done;
    }
    double *work = (double *)malloc((size_t)((m * n + 3 * k * k + 3 * k) * LANES) * sizeof(double));
    if (!work) {
        PyErr_NoMemory();
        goto done;
    }
    int finite;
    Py_BEGIN_ALLOW_THREADS
    finite = capacities(&batch, nb, m, n, power, noise, shortcut && power > 0.0, (double *)out.buf, work);
    Py_END_ALLOW_THREADS
    free(work);
    result = PyBool_FromLong(finite);
done:
    PyBuffer_Release(&in);
    PyBuffer_Release(&out);
    return result;
}

/* -------------------------------------------------------------------------------------------------- module */

static PyMethodDef methods[] = {
    {"pooled_sums", py_pooled_sums, METH_VARARGS,
     "pooled_sums(frames, p, out): uint8 (B, H, W, C) -> float32 out (B, H/p, W/p, C), sums over p x p cells."},
    {"gaussian_capacity", py_gaussian_capacity, METH_VARARGS,
     "gaussian_capacity(A, power, noise, out) -> bool: float64 out (N,) = capacity (nats) of each A (N, m, n); "
     "False if A holds NaN or inf."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "empbench_latent.native",
    "Compiled kernels of the latent evaluation path; import them through empbench_latent.kernels.", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_native(void) { return PyModule_Create(&module); }
