/* DenseWarper's epipolar fusion on the CPU: the bins of a fan of epipolar lines and the line maxima looked up by
 * every pixel (dwbench/methods/densewarper/fusion_kernel.py builds this file on first use and documents the
 * contract; fusion.py holds the numpy/torch twin, which defines every number computed here).
 *
 * The output must equal the numpy/torch path bit for bit, so every floating-point operation is one of numpy's,
 * in numpy's order: IEEE add, subtract, multiply, divide, sqrt, fmod and rint (round half to even) give the same
 * bits in C as in numpy's loops, provided the compiler neither contracts a * b + c into an FMA nor reassociates
 * (built with -ffp-contract=off and without -ffast-math). Nothing transcendental is computed here: the
 * arctangents, cosines and sines stay numpy's.
 *
 *   ef_bins: per fan, the bin of each pixel's line angle (fusion.py `_bin_angles`):
 *       ref = median(psi); a = psi - ref + pi/2, wrapped into [0, pi) where outside (numpy's remainder),
 *       a = a - pi/2 + ref; low = min(a); k = rint((a - low) / dpsi); count = max(k) + 1.
 *   ef_fuse: per bin line, the max of its view's heatmaps over S nearest-neighbour samples of the line clipped to
 *       the heatmap (fusion.py `_clip_lines`, `clip_sample_indices`), 0 for a line that misses it; then
 *       E[slot, j, pixel] = that max for the pixel's bin line.
 *
 * A max is exact whatever the order in which it meets its values, so threads split the lines and the outputs
 * freely and the result does not depend on the number of threads. Heatmaps holding a NaN are left to the torch
 * path (ef_fuse returns 1 before writing any output), whose max propagates it.
 */
#include <math.h>
#ifdef __AVX__
#include <immintrin.h>
#endif
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAX_THREADS 256
/* joints of a table row, rounded up to whole vectors of 8 floats */
#define LANES 8

/* 8 floats in whatever vector registers the target has (GCC/Clang vector extension) */
typedef float v8f __attribute__((vector_size(32)));
typedef int32_t v8i __attribute__((vector_size(32)));
static inline v8f load8(const float *p) { v8f v; memcpy(&v, p, sizeof v); return v; }
/* lane-wise a > b ? a : b: the max of values without NaN (the caller rules NaN out) */
static inline v8f max8(v8f a, v8f b) {
#ifdef __AVX__
    return (v8f)_mm256_max_ps((__m256)a, (__m256)b);
#else
    v8i m = a > b;
    return (v8f)(((v8i)a & m) | ((v8i)b & ~m));
#endif
}

/* r[c][k] <- r[k][c] */
static inline void transpose8(v8f *r) {
#ifdef __AVX__
    __m256 t0 = _mm256_unpacklo_ps((__m256)r[0], (__m256)r[1]), t1 = _mm256_unpackhi_ps((__m256)r[0], (__m256)r[1]);
    __m256 t2 = _mm256_unpacklo_ps((__m256)r[2], (__m256)r[3]), t3 = _mm256_unpackhi_ps((__m256)r[2], (__m256)r[3]);
    __m256 t4 = _mm256_unpacklo_ps((__m256)r[4], (__m256)r[5]), t5 = _mm256_unpackhi_ps((__m256)r[4], (__m256)r[5]);
    __m256 t6 = _mm256_unpacklo_ps((__m256)r[6], (__m256)r[7]), t7 = _mm256_unpackhi_ps((__m256)r[6], (__m256)r[7]);
    __m256 u0 = _mm256_shuffle_ps(t0, t2, 0x44), u1 = _mm256_shuffle_ps(t0, t2, 0xEE);
    __m256 u2 = _mm256_shuffle_ps(t1, t3, 0x44), u3 = _mm256_shuffle_ps(t1, t3, 0xEE);
    __m256 u4 = _mm256_shuffle_ps(t4, t6, 0x44), u5 = _mm256_shuffle_ps(t4, t6, 0xEE);
    __m256 u6 = _mm256_shuffle_ps(t5, t7, 0x44), u7 = _mm256_shuffle_ps(t5, t7, 0xEE);
    r[0] = (v8f)_mm256_permute2f128_ps(u0, u4, 0x20); r[1] = (v8f)_mm256_permute2f128_ps(u1, u5, 0x20);
    r[2] = (v8f)_mm256_permute2f128_ps(u2, u6, 0x20); r[3] = (v8f)_mm256_permute2f128_ps(u3, u7, 0x20);
    r[4] = (v8f)_mm256_permute2f128_ps(u0, u4, 0x31); r[5] = (v8f)_mm256_permute2f128_ps(u1, u5, 0x31);
    r[6] = (v8f)_mm256_permute2f128_ps(u2, u6, 0x31); r[7] = (v8f)_mm256_permute2f128_ps(u3, u7, 0x31);
#else
    v8f o[LANES];
    for (int c = 0; c < LANES; c++)
        for (int k = 0; k < LANES; k++) o[c][k] = r[k][c];
    memcpy(r, o, sizeof o);
#endif
}

/* out[0 .. 8 N) = max over the n table rows at offsets idx of their first 8 N floats, N vectors side by side
 * (independent chains, so the maxes overlap) */
#define MAX_ROWS(N)                                                                                             \
    static void max_rows_##N(const float *tab, const int32_t *idx, int n, float *out) {                      \
        v8f a[N];                                                                                               \
        for (int c = 0; c < N; c++) a[c] = load8(tab + idx[0] + LANES * c);                                     \
        for (int i = 1; i < n; i++) {                                                                           \
            const float *row = tab + idx[i];                                                                    \
            for (int c = 0; c < N; c++) a[c] = max8(load8(row + LANES * c), a[c]);                              \
        }                                                                                                       \
        memcpy(out, a, sizeof a);                                                                               \
    }
MAX_ROWS(1) MAX_ROWS(2) MAX_ROWS(3) MAX_ROWS(4)
typedef void (*MaxRows)(const float *, const int32_t *, int, float *);
static const MaxRows MAX_ROWS_OF[5] = {NULL, max_rows_1, max_rows_2, max_rows_3, max_rows_4};

static const double PI = 3.141592653589793;   /* np.pi */

typedef void *(*Worker)(void *);

/* run worker over jobs[0..threads): job 0 here, the others on threads; one that cannot start runs here */
static void run_jobs(Worker worker, void *jobs, size_t size, int threads) {
    pthread_t tid[MAX_THREADS];
    int started[MAX_THREADS] = {0};
    for (int t = 1; t < threads; t++)
        started[t] = pthread_create(&tid[t], NULL, worker, (char *)jobs + t * size) == 0;
    worker(jobs);
    for (int t = 1; t < threads; t++) {
        if (started[t]) pthread_join(tid[t], NULL);
        else worker((char *)jobs + t * size);
    }
}

static int clamp_threads(int threads, int64_t n) {
    if (threads > MAX_THREADS) threads = MAX_THREADS;
    if (threads > n) threads = (int)n;
    return threads < 1 ? 1 : threads;
}

/* ------------------------------------------------------------------------------------------------- bins */

/* numpy's float remainder a % b for b > 0: fmod, moved into [0, b) where negative, +0 where zero */
static double np_remainder(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) {
        if (m < 0.0) m += b;
    } else {
        m = 0.0;
    }
    return m;
}

/* the k-th smallest of a[0..n) (0-based), a reordered so that a[0..k) <= a[k] <= a[k+1..n) (Hoare selection) */
static double select_kth(double *a, int n, int k) {
    int l = 0, r = n - 1;
    while (l < r) {
        double x0 = a[l], x1 = a[(l + r) / 2], x2 = a[r];
        double x = x0 < x1 ? (x1 < x2 ? x1 : (x0 < x2 ? x2 : x0)) : (x0 < x2 ? x0 : (x1 < x2 ? x2 : x1));
        int i = l, j = r;
        do {
            while (a[i] < x) i++;
            while (x < a[j]) j--;
            if (i <= j) {
                double s = a[i]; a[i] = a[j]; a[j] = s;
                i++; j--;
            }
        } while (i <= j);
        if (j < k) l = i;
        if (k < i) r = j;
    }
    return a[k];
}

/* buckets of the median's histogram */
#define NB 1024

/* the bucket of x among NB buckets of [mn, mn + NB / scale]: monotone in x (each rounding is), so a bucket's values
 * are all >= those of the buckets below it */
static inline int bucket(double x, double mn, double scale) {
    int b = (int)((x - mn) * scale);
    return b < 0 ? 0 : (b >= NB ? NB - 1 : b);
}

/* the r-th smallest of a[0..n) (0-based), given each value's bucket and the bucket counts: selected among the
 * values of its bucket only */
static double rank_value(const double *a, const uint16_t *bk_of, int n, int r, const int *hist, double *scratch) {
    int bk = 0, below = 0;
    while (below + hist[bk] <= r) below += hist[bk++];
    int c = 0;
    for (int i = 0; i < n; i++) {
        scratch[c] = a[i];
        c += bk_of[i] == bk;       /* without a branch: the bucket's values are few and scattered */
    }
    return select_kth(scratch, c, r - below);
}

/* np.median of a[0..n): the middle value, or the two middle values' sum halved (numpy's mean of two). The
 * order statistics are exact: a histogram of the values narrows each to one bucket, searched exactly.
 * scratch: n + 1 doubles and n uint16 after them. */
static double median(double *scratch, const double *a, int n) {
    int k = n / 2;
    double mn = a[0], mx = a[0];
    for (int i = 1; i < n; i++) {
        mn = a[i] < mn ? a[i] : mn;
        mx = a[i] > mx ? a[i] : mx;
    }
    double scale = NB / (mx - mn);
    if (!(mx > mn) || !(scale > 0.0) || !isfinite(scale)) {     /* all equal, or a range the buckets cannot cut */
        memcpy(scratch, a, sizeof(double) * (size_t)n);
        double hi = select_kth(scratch, n, k);
        if (n % 2) return hi;
        double lo = scratch[0];
        for (int i = 1; i < k; i++) lo = scratch[i] > lo ? scratch[i] : lo;
        return (lo + hi) / 2.0;
    }
    uint16_t *bk_of = (uint16_t *)(scratch + n + 1);
    for (int i = 0; i < n; i++) bk_of[i] = (uint16_t)bucket(a[i], mn, scale);
    int hist4[4][NB], hist[NB];
    memset(hist4, 0, sizeof hist4);
    int i = 0;
    for (; i + 4 <= n; i += 4)     /* four counters, so that runs of one bucket do not wait on each other */
        for (int q = 0; q < 4; q++) hist4[q][bk_of[i + q]]++;
    for (; i < n; i++) hist4[0][bk_of[i]]++;
    for (int b = 0; b < NB; b++) hist[b] = hist4[0][b] + hist4[1][b] + hist4[2][b] + hist4[3][b];
    double hi = rank_value(a, bk_of, n, k, hist, scratch);
    if (n % 2) return hi;
    double lo = rank_value(a, bk_of, n, k - 1, hist, scratch);
    return (lo + hi) / 2.0;
}

typedef struct {
    int n; double *psi; const double *dpsi; int64_t *k; double *low; int64_t *count; int start, stop, failed;
} BinJob;

static void *bin_fans(void *arg) {
    BinJob *job = (BinJob *)arg;
    int n = job->n;
    double *scratch = (double *)malloc(sizeof(double) * ((size_t)n + 1) + sizeof(uint16_t) * (size_t)n);
    if (!scratch) { job->failed = 1; return NULL; }
    const double half_pi = PI / 2;
    for (int p = job->start; p < job->stop; p++) {
        double *a = job->psi + (size_t)p * n;
        double ref = median(scratch, a, n);
        /* numpy's passes, each over the whole fan (so that they vectorise), the remainder only where it wraps */
        int wraps = 0;
        for (int i = 0; i < n; i++) {
            double x = a[i] - ref;
            x = x + half_pi;
            a[i] = x;
            wraps |= (x < 0.0) | (x >= PI);
        }
        if (wraps)
            for (int i = 0; i < n; i++)
                if (a[i] < 0.0 || a[i] >= PI) a[i] = np_remainder(a[i], PI);
        double low = INFINITY;
        for (int i = 0; i < n; i++) {
            double x = a[i] - half_pi;
            x = x + ref;
            a[i] = x;
            low = x < low ? x : low;
        }
        double dpsi = job->dpsi[p];
        for (int i = 0; i < n; i++) a[i] = rint((a[i] - low) / dpsi);
        int64_t *k = job->k + (size_t)p * n, kmax = 0;
        int out_of_range = 0;
        for (int i = 0; i < n; i++) {
            out_of_range |= !(a[i] < 2147483647.0);      /* a fan of 2^31 bins: left to numpy */
            int64_t b = out_of_range ? 0 : (int64_t)a[i];
            k[i] = b;
            kmax = b > kmax ? b : kmax;
        }
        if (out_of_range) { job->failed = 2; break; }
        job->low[p] = low;
        job->count[p] = kmax + 1;
    }
    free(scratch);
    return NULL;
}

/* bins of P fans of n line angles each: psi (P, n) rad (overwritten with the wrapped angles), dpsi (P) rad ->
 * k (P, n), low (P), count (P); 0, -1 where memory ran out, or -2 for a bin past 2^31 (outputs incomplete).
 * Angles must be finite (the caller checks). */
int ef_bins(int P, int n, double *psi, const double *dpsi, int64_t *k, double *low, int64_t *count, int threads) {
    if (P <= 0 || n <= 0) return 0;
    threads = clamp_threads(threads, P);
    BinJob jobs[MAX_THREADS];
    for (int t = 0; t < threads; t++)
        jobs[t] = (BinJob){n, psi, dpsi, k, low, count, (int)((int64_t)P * t / threads),
                           (int)((int64_t)P * (t + 1) / threads), 0};
    run_jobs(bin_fans, jobs, sizeof(BinJob), threads);
    int rc = 0;
    for (int t = 0; t < threads; t++)
        if (jobs[t].failed) rc = jobs[t].failed == 2 && rc == 0 ? -2 : -1;
    return rc;
}

/* --------------------------------------------------------------------------------------- line maxima */

typedef struct {
    int M, J, Jp, H, W, S;
    const float *h;          /* (M, J, H, W) heatmaps */
    float *table;            /* (M, H*W, Jp): a pixel's joints side by side */
    int L;
    const double *lines;     /* (L, 3) a x + b y + c = 0, heatmap px */
    const int64_t *view;     /* (L) the view m each line lies in */
    float *line_max;         /* (L, Jp) */
    int NF;
    const int64_t *first, *count, *slot; /* (NF) */
    const int32_t *bin;      /* (NF, H*W) each pixel's line, first[f] + pixel_bin[f, pixel] (checked) */
    float *E;                /* (*, J, H*W): fan f fills E[slot[f]] */
    const double *step;      /* (S) i / max(S - 1, 1) */
} Pass;

typedef struct { const Pass *p; int64_t start, stop; int failed; } Job;

/* the joint-last table of views [start, stop); failed = 1 where a value is NaN. Blocks of 8 pixels x 8 joints
 * are read as 8 vectors along the pixels and transposed in registers (joints past J read as 0) */
static void *fill_table(void *arg) {
    Job *job = (Job *)arg;
    const Pass *p = job->p;
    int HW = p->H * p->W, J = p->J, Jp = p->Jp;
    v8i nan = {0};
    for (int64_t m = job->start; m < job->stop; m++) {
        float *t = p->table + (size_t)m * HW * Jp;
        const float *src = p->h + (size_t)m * J * HW;
        int f = 0;
        for (; f + LANES <= HW; f += LANES)
            for (int j0 = 0; j0 < Jp; j0 += LANES) {
                v8f r[LANES];
                for (int c = 0; c < LANES; c++) {
                    r[c] = j0 + c < J ? load8(src + (size_t)(j0 + c) * HW + f) : (v8f){0};
                    nan |= r[c] != r[c];
                }
                transpose8(r);
                for (int c = 0; c < LANES; c++) memcpy(t + (size_t)(f + c) * Jp + j0, &r[c], sizeof(v8f));
            }
        for (; f < HW; f++)
            for (int j = 0; j < Jp; j++) {
                float v = j < J ? src[(size_t)j * HW + f] : 0.0f;
                nan[0] |= -(v != v);
                t[(size_t)f * Jp + j] = v;
            }
    }
    int any = 0;
    for (int c = 0; c < LANES; c++) any |= nan[c] != 0;
    job->failed = any;
    return NULL;
}

/* a line clipped to [0, W-1] x [0, H-1] as fusion.py's _clip_lines computes it (np.maximum / np.minimum are
 * plain comparisons here: the values are finite or the line is rejected); 0 where it misses */
static int clip_line(const double *ln, int H, int W, double *lo_out, double *hi_out, double *px_out,
                     double *py_out, double *dx_out, double *dy_out) {
    double a = ln[0], b = ln[1], c = ln[2];
    double nn2 = a * a + b * b;
    int ok = nn2 > 1e-300;
    if (!ok) return 0;
    double cx = (W - 1) / 2.0, cy = (H - 1) / 2.0;
    double k = (a * cx + b * cy + c) / nn2;
    double px = cx - k * a, py = cy - k * b;
    double norm = sqrt(nn2);
    double dx = -b / norm, dy = a / norm;
    double lo = -INFINITY, hi = INFINITY;
    const double ps[2] = {px, py}, ds[2] = {dx, dy}, tops[2] = {W - 1.0, H - 1.0};
    for (int i = 0; i < 2; i++) {
        double p = ps[i], d = ds[i], top = tops[i];
        if (d != 0) {
            double t1 = (0.0 - p) / d, t2 = (top - p) / d;
            double tmin = t1 < t2 ? t1 : t2, tmax = t1 > t2 ? t1 : t2;
            if (!(tmin <= lo)) lo = tmin;      /* np.maximum(lo, tmin), NaN-propagating */
            if (!(tmax >= hi)) hi = tmax;      /* np.minimum(hi, tmax) */
        } else if (!(p >= 0.0 && p <= top)) {
            return 0;
        }
    }
    if (!(lo <= hi)) return 0;
    *lo_out = lo; *hi_out = hi; *px_out = px; *py_out = py; *dx_out = dx; *dy_out = dy;
    return 1;
}

#ifdef __AVX2__
/* PACK[m]: the lanes set in the 8-bit mask m, in order (the shuffle that moves them to the front) */
static int32_t PACK[256][LANES];
static pthread_once_t pack_once = PTHREAD_ONCE_INIT;
static void fill_pack(void) {
    for (int m = 0; m < 256; m++) {
        int c = 0;
        for (int k = 0; k < LANES; k++)
            if (m >> k & 1) PACK[m][c++] = k;
        for (; c < LANES; c++) PACK[m][c] = 0;
    }
}
#endif

/* uniq[0 .. n) = a[0 .. S) without the elements equal to the one before them; returns n (S >= 1) */
static int distinct(const int32_t *a, int S, int32_t *uniq) {
    int n = 1, i = 1;
    uniq[0] = a[0];
#ifdef __AVX2__
    for (; i + LANES <= S; i += LANES) {
        __m256i v = _mm256_loadu_si256((const __m256i *)(a + i));
        __m256i before = _mm256_loadu_si256((const __m256i *)(a + i - 1));
        int m = ~_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(v, before))) & 0xFF;
        __m256i perm = _mm256_loadu_si256((const __m256i *)PACK[m]);
        _mm256_storeu_si256((__m256i *)(uniq + n), _mm256_permutevar8x32_epi32(v, perm));
        n += __builtin_popcount(m);
    }
#endif
    for (; i < S; i++) {
        uniq[n] = a[i];
        n += a[i] != a[i - 1];
    }
    return n;
}

/* the maxima of lines [start, stop) */
static void *max_lines(void *arg) {
    Job *job = (Job *)arg;
    const Pass *p = job->p;
    int H = p->H, W = p->W, S = p->S, Jp = p->Jp, HW = H * W;
    int32_t *idx = (int32_t *)malloc(sizeof(int32_t) * ((size_t)S + LANES));
    int32_t *uniq = (int32_t *)malloc(sizeof(int32_t) * ((size_t)S + LANES));
    if (!idx || !uniq) { free(idx); free(uniq); job->failed = 1; return NULL; }
    for (int64_t l = job->start; l < job->stop; l++) {
        float *out = p->line_max + (size_t)l * Jp;
        double lo, hi, px, py, dx, dy;
        if (!clip_line(p->lines + 3 * l, H, W, &lo, &hi, &px, &py, &dx, &dy)) {
            memset(out, 0, sizeof(float) * (size_t)Jp);
            continue;
        }
        double w = hi - lo, Wm = W - 1.0, Hm = H - 1.0;
        for (int i = 0; i < S; i++) {
            double t = lo + w * p->step[i];
            double col = rint(px + t * dx), row = rint(py + t * dy);
            col = col > 0.0 ? col : 0.0;
            col = col < Wm ? col : Wm;
            row = row > 0.0 ? row : 0.0;
            row = row < Hm ? row : Hm;
            idx[i] = (int32_t)((row * W + col) * Jp);      /* integers below 2^31: exact in double */
        }
        /* samples < 1 px apart repeat the pixel before: each run is read once (a max does not depend on it) */
        int n = distinct(idx, S, uniq);
        const float *tab = p->table + (size_t)p->view[l] * HW * Jp;
        for (int j = 0; j < Jp; j += 4 * LANES) {
            int nv = (Jp - j) / LANES < 4 ? (Jp - j) / LANES : 4;
            MAX_ROWS_OF[nv](tab + j, uniq, n, out + j);
        }
    }
    free(idx);
    free(uniq);
    return NULL;
}

/* the lookups of fans [start, stop): 8 pixels at a time, their lines' rows of maxima read as vectors and
 * transposed, so that each joint's 8 values are one store */
static void *look_up(void *arg) {
    Job *job = (Job *)arg;
    const Pass *p = job->p;
    int HW = p->H * p->W, J = p->J, Jp = p->Jp;
    for (int64_t f = job->start; f < job->stop; f++) {
        const int32_t *bin = p->bin + (size_t)f * HW;
        float *dst = p->E + (size_t)p->slot[f] * J * HW;
        int i = 0;
        for (; i + LANES <= HW; i += LANES) {
            const float *rows[LANES];
            for (int k = 0; k < LANES; k++) rows[k] = p->line_max + (size_t)bin[i + k] * Jp;
            for (int j0 = 0; j0 < J; j0 += LANES) {
                v8f r[LANES];
                for (int k = 0; k < LANES; k++) r[k] = load8(rows[k] + j0);
                transpose8(r);
                int nj = J - j0 < LANES ? J - j0 : LANES;
                for (int c = 0; c < nj; c++) memcpy(dst + (size_t)(j0 + c) * HW + i, &r[c], sizeof(v8f));
            }
        }
        for (; i < HW; i++)
            for (int j = 0; j < J; j++) dst[(size_t)j * HW + i] = p->line_max[(size_t)bin[i] * Jp + j];
    }
    return NULL;
}

static int run(Worker worker, const Pass *p, int64_t n, int threads) {
    threads = clamp_threads(threads, n);
    Job jobs[MAX_THREADS];
    for (int t = 0; t < threads; t++) jobs[t] = (Job){p, n * t / threads, n * (t + 1) / threads, 0};
    run_jobs(worker, jobs, sizeof(Job), threads);
    int failed = 0;
    for (int t = 0; t < threads; t++) failed |= jobs[t].failed;
    return failed;
}

/* The line maxima of one pass and their lookup into E (module doc).
 *   h (M, J, H, W) float32; lines (L, 3) float64 heatmap px, view (L) the view of each line in [0, M);
 *   first, count, slot (NF), pixel_bin (NF, H*W): fan f's lines are lines[first[f] .. first[f] + count[f]),
 *   pixel i of its view v reads line first[f] + pixel_bin[f, i], into E[slot[f], :, i] (E: (*, J, H*W));
 *   S samples per line; ND diagonal blocks: E[diag_slot[d]] = h[diag_view[d]] (J, H*W), copied as they are.
 * Returns 0; 1 where h holds a NaN (nothing written); -1 where memory ran out; -2 for a bin outside its fan or
 * a bad size (E then incomplete). */
int ef_fuse(int M, int J, int H, int W, int S, const float *h, int L, const double *lines, const int64_t *view,
            int NF, const int64_t *first, const int64_t *count, const int64_t *pixel_bin, const int64_t *slot,
            int ND, const int64_t *diag_view, const int64_t *diag_slot, float *E, int threads) {
    if (M <= 0 || J <= 0 || H <= 0 || W <= 0 || S <= 0 || L < 0 || NF < 0 || ND < 0) return -2;
    for (int d = 0; d < ND; d++)
        if (diag_view[d] < 0 || diag_view[d] >= M) return -2;
    int Jp = (J + LANES - 1) / LANES * LANES, HW = H * W;
    if ((int64_t)H * W * Jp >= INT32_MAX) return -2;  /* table offsets are int32 */
    for (int l = 0; l < L; l++)
        if (view[l] < 0 || view[l] >= M) return -2;
    for (int f = 0; f < NF; f++)
        if (first[f] < 0 || count[f] < 1 || first[f] + count[f] > L) return -2;
    float *table = (float *)malloc(sizeof(float) * (size_t)M * HW * Jp);
    float *line_max = (float *)malloc(sizeof(float) * ((size_t)L * Jp + 1));
    double *step = (double *)malloc(sizeof(double) * (size_t)S);
    int32_t *bin = (int32_t *)malloc(sizeof(int32_t) * ((size_t)NF * HW + 1));
    int rc = 0;
    if (!table || !line_max || !step || !bin) { rc = -1; goto done; }
    for (int64_t f = 0; f < NF; f++)
        for (int i = 0; i < HW; i++) {
            int64_t b = pixel_bin[f * HW + i];
            if (b < 0 || b >= count[f]) { rc = -2; goto done; }
            bin[f * HW + i] = (int32_t)(first[f] + b);
        }
    for (int i = 0; i < S; i++) step[i] = (double)i / (double)(S > 1 ? S - 1 : 1);
#ifdef __AVX2__
    pthread_once(&pack_once, fill_pack);
#endif
    Pass p = {M, J, Jp, H, W, S, h, table, L, lines, view, line_max, NF, first, count, slot, bin, E, step};
    if (run(fill_table, &p, M, threads)) { rc = 1; goto done; }
    if (run(max_lines, &p, L, threads)) { rc = -1; goto done; }
    run(look_up, &p, NF, threads);
    for (int d = 0; d < ND; d++)
        memcpy(E + (size_t)diag_slot[d] * J * HW, h + (size_t)diag_view[d] * J * HW, sizeof(float) * (size_t)J * HW);
done:
    free(table); free(line_max); free(step); free(bin);
    return rc;
}
