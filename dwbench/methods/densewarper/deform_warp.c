/* The Warper's deformable warp on the CPU, fused: offset upsampling, bilinear sampling and the joint mixing of
 * every branch in one pass, so that no sampling grid or column buffer is written (dwbench/methods/densewarper/
 * kernel.py builds this file on first use and documents the contract; warper.py holds the PyTorch twin).
 *
 *   out[b, jo, y, x] = sum_t wm[jo, t] * bilinear(img[b, ji], y - dil_d + (k / 3) dil_d + dy,
 *                                                  x - dil_d + (k % 3) dil_d + dx)
 *   over the tap channels t = (d * J + ji) * 9 + k (branch d, input joint ji, tap k)
 *   (dy, dx) = the offsets off[d, b, ji, k, 0 / 1] (pooled h x w, px) upsampled bilinearly to (y, x):
 *              rows first, t[c] = ra0[y] off[r0[y], c] + ra1[y] off[r1[y], c], then
 *              cb0[x] t[c0[x]] + cb1[x] t[c1[x]] (the two nonzeros of F.interpolate's weights)
 *   bilinear: pixel centres at integers, zero outside the image (grid_sample, align_corners=True, zeros).
 *
 * The backward visits only the pixels where the output gradient is nonzero (the loss reads soft-argmax windows):
 * the caller passes those pixels and their gradients.  Work is split into contiguous slices per thread and every
 * sum runs in a fixed order, so the results do not depend on the number of threads.
 */
#include <math.h>
#ifdef __AVX512F__
#include <immintrin.h>
#endif
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    int B, J, H, W, h, w, D;
    const float *img;   /* (B, J, H + 2 PAD, W + 2 PAD): the map with a zero border */
    const float *off;   /* (D, B, J, 9, 2, h, w) px, (dy, dx) */
    const int32_t *dil; /* (D) */
    const int32_t *r0, *r1; const float *ra0, *ra1; /* (H) row upsampling */
    const int32_t *c0, *c1; const float *cb0, *cb1; /* (W) column upsampling */
} Problem;

/* position of the sample, clamped so that the integer cast is defined (beyond the border every corner is 0);
 * NaN goes to lo, so a diverged model reads zeros instead of memory outside the map */
static inline float clampf(float v, float lo, float hi) { return v > lo ? (v < hi ? v : hi) : lo; }

/* zero border of the sampled map: positions are clamped to [-2, size + 1], whose corners lie within 3 px */
#define PAD 3

/* bilinear read of the zero-padded map m (row stride Wp) at image px (yy, xx): every corner of the clamped
 * position is a valid read and out-of-image corners read 0, so it is branch-free and vectorises (gathers; GCC
 * vectorises the calling loops only when this is inlined, hence always_inline) */
static inline __attribute__((always_inline)) float sample_padded(const float *m, int Wp, float Hf, float Wf, float yy, float xx) {
    yy = clampf(yy, -2.0f, Hf + 1.0f);
    xx = clampf(xx, -2.0f, Wf + 1.0f);
    float fy = floorf(yy), fx = floorf(xx);
    float ly = yy - fy, lx = xx - fx;
    int i = ((int)fy + PAD) * Wp + (int)fx + PAD;
    return (1.0f - ly) * ((1.0f - lx) * m[i] + lx * m[i + 1]) + ly * ((1.0f - lx) * m[i + Wp] + lx * m[i + Wp + 1]);
}

/* ---------------------------------------------------------------- forward: rows (b, y) split over threads */

typedef struct { const Problem *p; const float *wmT; float *out; int start, stop, failed; } FwdJob;

/* 16 floats in whatever vector registers the target has (GCC/Clang vector extension) */
typedef float v16f __attribute__((vector_size(64)));
static inline v16f load16(const float *p) { v16f v; memcpy(&v, p, sizeof v); return v; }

/* acc[jo0 .. jo0 + N) x 16 columns = wmT[:, jo0 ..]^T @ S[:, x0 .. x0 + 16): N sums held in registers while the
 * T sample rows stream past */
#define MIX_BLOCK(N)                                                                                            \
    static void mix_block_##N(const float *wmT, const float *S, int J, int T, int W, int jo0, int x0,       \
                              float *acc) {                                                                     \
        v16f a[N];                                                                                              \
        for (int j = 0; j < N; j++) a[j] = (v16f){0};                                                         \
        for (int t = 0; t < T; t++) {                                                                           \
            v16f sv = load16(S + (size_t)t * W + x0);                                                           \
            const float *wr = wmT + (size_t)t * J + jo0;                                                        \
            for (int j = 0; j < N; j++) a[j] += wr[j] * sv;                                                     \
        }                                                                                                       \
        for (int j = 0; j < N; j++) memcpy(acc + (size_t)(jo0 + j) * W + x0, &a[j], sizeof(v16f));             \
    }
MIX_BLOCK(1) MIX_BLOCK(2) MIX_BLOCK(3) MIX_BLOCK(4) MIX_BLOCK(5) MIX_BLOCK(6) MIX_BLOCK(7) MIX_BLOCK(8)
MIX_BLOCK(9)
typedef void (*MixBlock)(const float *, const float *, int, int, int, int, int, float *);
static const MixBlock MIX_BLOCKS[10] = {NULL, mix_block_1, mix_block_2, mix_block_3, mix_block_4, mix_block_5,
                                        mix_block_6, mix_block_7, mix_block_8, mix_block_9};

/* acc (J, W) = wmT (T, J)^T @ S (T, W): the joint mixing of one output row, in blocks of up to 9 joints x 16
 * columns (17 joints: 9 + 8) */
static void mix_row(const float *wmT, const float *S, int J, int T, int W, float *acc) {
    int x0 = 0, nblocks = (J + 8) / 9;
    for (; x0 + 16 <= W; x0 += 16)
        for (int i = 0, jo0 = 0; i < nblocks; i++) {
            int nb = (J - jo0) / (nblocks - i);  /* spread the joints evenly over the blocks */
            MIX_BLOCKS[nb](wmT, S, J, T, W, jo0, x0, acc);
            jo0 += nb;
        }
    for (int jo = 0; jo < J; jo++)  /* the columns left over when W is not a multiple of 16 */
        for (int x = x0; x < W; x++) {
            float a = 0.0f;
            for (int t = 0; t < T; t++) a += wmT[(size_t)t * J + jo] * S[(size_t)t * W + x];
            acc[(size_t)jo * W + x] = a;
        }
}

/* one tap channel's samples along output row y: s[x] = bilinear(m, by + dy(x), x + bx + dx(x)) with (dy, dx)
 * the row-interpolated offsets ty, tx (w) upsampled along the columns. The map is zero-padded by PAD px, so
 * every corner of a clamped position is a valid read and out-of-image corners read 0: branch-free */
static void sample_row(const float *restrict m, int Wp, float Hf, float Wf, float by, int bx,
                       const float *restrict ty, const float *restrict tx, int w, const int32_t *restrict c0,
                       const int32_t *restrict c1, const float *restrict cb0, const float *restrict cb1, int W,
                       float *restrict s) {
    int x = 0;
#ifdef __AVX512F__
    /* the same arithmetic, 16 columns at a time: the column upsampling as register permutes of the (at most 16)
     * pooled offsets, and each pair of horizontal neighbours read by one 64-bit gather */
    if (w <= 16) {
        __mmask16 wmask = (__mmask16)(w >= 16 ? 0xFFFFu : (1u << w) - 1u);
        __m512 tyv = _mm512_maskz_loadu_ps(wmask, ty), txv = _mm512_maskz_loadu_ps(wmask, tx);
        __m512 lo = _mm512_set1_ps(-2.0f), hiy = _mm512_set1_ps(Hf + 1.0f), hix = _mm512_set1_ps(Wf + 1.0f);
        __m512 one = _mm512_set1_ps(1.0f), byv = _mm512_set1_ps(by);
        __m512 lane = _mm512_setr_ps(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        __m512i odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
        __m512i padv = _mm512_set1_epi32(PAD), wpv = _mm512_set1_epi32(Wp);
        for (; x + 16 <= W; x += 16) {
            __m512i i0 = _mm512_loadu_si512(c0 + x), i1 = _mm512_loadu_si512(c1 + x);
            __m512 w0 = _mm512_loadu_ps(cb0 + x), w1 = _mm512_loadu_ps(cb1 + x);
            __m512 dy = _mm512_add_ps(_mm512_mul_ps(w0, _mm512_permutexvar_ps(i0, tyv)),
                                      _mm512_mul_ps(w1, _mm512_permutexvar_ps(i1, tyv)));
            __m512 dx = _mm512_add_ps(_mm512_mul_ps(w0, _mm512_permutexvar_ps(i0, txv)),
                                      _mm512_mul_ps(w1, _mm512_permutexvar_ps(i1, txv)));
            __m512 yy = _mm512_min_ps(_mm512_max_ps(_mm512_add_ps(byv, dy), lo), hiy);
            __m512 xx = _mm512_add_ps(_mm512_add_ps(_mm512_set1_ps((float)(x + bx)), lane), dx);
            xx = _mm512_min_ps(_mm512_max_ps(xx, lo), hix);
            __m512 fy = _mm512_roundscale_ps(yy, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
            __m512 fx = _mm512_roundscale_ps(xx, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
            __m512 ly = _mm512_sub_ps(yy, fy), lx = _mm512_sub_ps(xx, fx);
            __m512i idx = _mm512_add_epi32(_mm512_mullo_epi32(_mm512_add_epi32(_mm512_cvttps_epi32(fy), padv), wpv),
                                           _mm512_add_epi32(_mm512_cvttps_epi32(fx), padv));
            __m256i ilo = _mm512_castsi512_si256(idx), ihi = _mm512_extracti64x4_epi64(idx, 1);
            __m512 tlo = _mm512_castsi512_ps(_mm512_i32gather_epi64(ilo, (const void *)m, 4));
            __m512 thi = _mm512_castsi512_ps(_mm512_i32gather_epi64(ihi, (const void *)m, 4));
            __m512 blo = _mm512_castsi512_ps(_mm512_i32gather_epi64(ilo, (const void *)(m + Wp), 4));
            __m512 bhi = _mm512_castsi512_ps(_mm512_i32gather_epi64(ihi, (const void *)(m + Wp), 4));
            __m512 v00 = _mm512_permutex2var_ps(tlo, even, thi), v01 = _mm512_permutex2var_ps(tlo, odd, thi);
            __m512 v10 = _mm512_permutex2var_ps(blo, even, bhi), v11 = _mm512_permutex2var_ps(blo, odd, bhi);
            __m512 hy = _mm512_sub_ps(one, ly), hx = _mm512_sub_ps(one, lx);
            __m512 top = _mm512_add_ps(_mm512_mul_ps(hx, v00), _mm512_mul_ps(lx, v01));
            __m512 bot = _mm512_add_ps(_mm512_mul_ps(hx, v10), _mm512_mul_ps(lx, v11));
            _mm512_storeu_ps(s + x, _mm512_add_ps(_mm512_mul_ps(hy, top), _mm512_mul_ps(ly, bot)));
        }
    }
#endif
    if (w == W) {  /* offsets at full resolution (offset_stride 1): the upsampling is the identity */
        for (; x < W; x++) s[x] = sample_padded(m, Wp, Hf, Wf, by + ty[x], (float)(x + bx) + tx[x]);
        return;
    }
    for (; x < W; x++) {
        float dy = cb0[x] * ty[c0[x]] + cb1[x] * ty[c1[x]];
        float dx = cb0[x] * tx[c0[x]] + cb1[x] * tx[c1[x]];
        s[x] = sample_padded(m, Wp, Hf, Wf, by + dy, (float)(x + bx) + dx);
    }
}

static void *forward_rows(void *arg) {
    FwdJob *job = (FwdJob *)arg;
    const Problem *p = job->p;
    int J = p->J, H = p->H, W = p->W, h = p->h, w = p->w, T = p->D * J * 9;
    float *acc = (float *)malloc(sizeof(float) * (size_t)J * W);
    float *S = (float *)malloc(sizeof(float) * (size_t)T * W);   /* one output row's samples, tap channel t */
    float *ty = (float *)malloc(sizeof(float) * (size_t)w), *tx = (float *)malloc(sizeof(float) * (size_t)w);
    if (!acc || !S || !ty || !tx) {  /* reported by dw_forward; free(NULL) is a no-op */
        job->failed = 1;
        free(acc); free(S); free(ty); free(tx);
        return NULL;
    }
    float Hf = (float)H, Wf = (float)W;
    int Wp = W + 2 * PAD, Hp = H + 2 * PAD;
    for (int item = job->start; item < job->stop; item++) {
        int b = item / H, y = item % H;
        int r0 = p->r0[y], r1 = p->r1[y];
        float a0 = p->ra0[y], a1 = p->ra1[y];
        for (int d = 0; d < p->D; d++) {
            int dl = p->dil[d];
            for (int ji = 0; ji < J; ji++) {
                const float *m = p->img + ((size_t)b * J + ji) * Hp * Wp;
                for (int k = 0; k < 9; k++) {
                    const float *oy = p->off + ((((size_t)d * p->B + b) * J + ji) * 9 + k) * 2 * h * w;
                    const float *ox = oy + (size_t)h * w;
                    for (int c = 0; c < w; c++) {
                        ty[c] = a0 * oy[r0 * w + c] + a1 * oy[r1 * w + c];
                        tx[c] = a0 * ox[r0 * w + c] + a1 * ox[r1 * w + c];
                    }
                    sample_row(m, Wp, Hf, Wf, (float)(y - dl + (k / 3) * dl), -dl + (k % 3) * dl, ty, tx, w,
                               p->c0, p->c1, p->cb0, p->cb1, W, S + (((size_t)d * J + ji) * 9 + k) * W);
                }
            }
        }
        mix_row(job->wmT, S, J, T, W, acc);
        for (int jo = 0; jo < J; jo++)
            memcpy(job->out + (((size_t)b * J + jo) * H + y) * W, acc + (size_t)jo * W, sizeof(float) * W);
    }
    free(acc); free(S); free(ty); free(tx);
    return NULL;
}

/* ------------------------------------------- backward: (b, ji) split over threads, active pixels vectorised */

typedef struct {
    const Problem *p;
    const int32_t *ay, *ax; /* (B, A) row and column of the active pixels; the first cnt[b] are valid */
    const int32_t *cnt;   /* (B) */
    int A;
    const float *G;       /* (B, T, A) gradient of each tap channel's sample: wm^T @ output gradient */
    float *S;             /* (B, T, A) out: the samples (for the weights' gradient), 0 past cnt[b] */
    float *g_off;         /* (D, B, J, 9, 2, h, w) out */
    int start, stop;      /* range of b * J + ji */
    int failed;           /* out: 1 where this job's buffers could not be allocated */
} BwdJob;

/* the samples of one tap channel at the n active pixels (ay, ax) and the gradient G of each, pushed to the
 * sample position: gy, gx (the forward's expressions, term for term; vectorised with gathers) */
static void tap_samples(int n, const int32_t *restrict ay, const int32_t *restrict ax,
                        const int32_t *restrict tr0, const int32_t *restrict tr1, const int32_t *restrict tc0,
                        const int32_t *restrict tc1, const float *restrict ta0, const float *restrict ta1,
                        const float *restrict tb0, const float *restrict tb1, const float *restrict oy,
                        const float *restrict ox, int w, const float *restrict m, int Wp, float oy0, float ox0,
                        float Hf, float Wf, const float *restrict G, float *restrict S, float *restrict gy,
                        float *restrict gx) {
    for (int q = 0; q < n; q++) {
        int y = ay[q], x = ax[q];
        int r0 = tr0[y], r1 = tr1[y], c0 = tc0[x], c1 = tc1[x];
        float a0 = ta0[y], a1 = ta1[y], b0 = tb0[x], b1 = tb1[x];
        float dy = b0 * (a0 * oy[r0 * w + c0] + a1 * oy[r1 * w + c0]) + b1 * (a0 * oy[r0 * w + c1] + a1 * oy[r1 * w + c1]);
        float dx = b0 * (a0 * ox[r0 * w + c0] + a1 * ox[r1 * w + c0]) + b1 * (a0 * ox[r0 * w + c1] + a1 * ox[r1 * w + c1]);
        float yy = clampf((float)y + oy0 + dy, -2.0f, Hf + 1.0f);
        float xx = clampf((float)x + ox0 + dx, -2.0f, Wf + 1.0f);
        float fy = floorf(yy), fx = floorf(xx);
        float ly = yy - fy, lx = xx - fx, hy = 1.0f - ly, hx = 1.0f - lx;
        int i = ((int)fy + PAD) * Wp + (int)fx + PAD;
        float v00 = m[i], v01 = m[i + 1], v10 = m[i + Wp], v11 = m[i + Wp + 1];
        S[q] = hy * (hx * v00 + lx * v01) + ly * (hx * v10 + lx * v11);
        gx[q] = G[q] * (hy * (v01 - v00) + ly * (v11 - v10));
        gy[q] = G[q] * (hx * (v10 - v00) + lx * (v11 - v01));
    }
}

static void *backward_tasks(void *arg) {
    BwdJob *job = (BwdJob *)arg;
    const Problem *p = job->p;
    int J = p->J, H = p->H, W = p->W, h = p->h, w = p->w, A = job->A, T = p->D * J * 9;
    int Wp = W + 2 * PAD, Hp = H + 2 * PAD;
    float Hf = (float)H, Wf = (float)W;
    float *restrict gy = (float *)malloc(sizeof(float) * (size_t)A);
    float *restrict gx = (float *)malloc(sizeof(float) * (size_t)A);
    float *cy = (float *)malloc(sizeof(float) * (size_t)w), *cx = (float *)malloc(sizeof(float) * (size_t)w);
    if (!gy || !gx || !cy || !cx) {  /* reported by dw_backward */
        job->failed = 1;
        free(gy); free(gx); free(cy); free(cx);
        return NULL;
    }
    const int32_t *restrict tr0 = p->r0, *restrict tr1 = p->r1, *restrict tc0 = p->c0, *restrict tc1 = p->c1;
    const float *restrict ta0 = p->ra0, *restrict ta1 = p->ra1, *restrict tb0 = p->cb0, *restrict tb1 = p->cb1;
    for (int task = job->start; task < job->stop; task++) {
        int b = task / J, ji = task % J, n = job->cnt[b];
        const int32_t *restrict ay = job->ay + (size_t)b * A, *restrict ax = job->ax + (size_t)b * A;
        const float *restrict m = p->img + ((size_t)b * J + ji) * Hp * Wp;
        for (int d = 0; d < p->D; d++) {
            int dl = p->dil[d];
            for (int k = 0; k < 9; k++) {
                size_t base = ((((size_t)d * p->B + b) * J + ji) * 9 + k) * 2 * h * w;
                const float *restrict oy = p->off + base, *restrict ox = oy + (size_t)h * w;
                float *goy = job->g_off + base, *gox = goy + (size_t)h * w;
                size_t t = ((size_t)d * J + ji) * 9 + k;
                const float *restrict G = job->G + ((size_t)b * T + t) * A;
                float *restrict S = job->S + ((size_t)b * T + t) * A;
                memset(goy, 0, sizeof(float) * 2 * (size_t)h * w);  /* this task's own slices */
                memset(S + n, 0, sizeof(float) * (size_t)(A - n));
                float oy0 = (float)(-dl + (k / 3) * dl), ox0 = (float)(-dl + (k % 3) * dl);
                tap_samples(n, ay, ax, tr0, tr1, tc0, tc1, ta0, ta1, tb0, tb1, oy, ox, w, m, Wp, oy0, ox0, Hf, Wf,
                            G, S, gy, gx);
                /* back through the upsampling: along the columns into one pooled-resolution row per image row
                 * (the active pixels come row by row), then that row into the two pooled rows it was
                 * interpolated from, once per image row */
                int q = 0;
                while (q < n) {
                    int y = ay[q];
                    memset(cy, 0, sizeof(float) * (size_t)w);
                    memset(cx, 0, sizeof(float) * (size_t)w);
                    for (; q < n && ay[q] == y; q++) {
                        int x = ax[q], c0 = tc0[x], c1 = tc1[x];
                        float b0 = tb0[x], b1 = tb1[x];
                        cy[c0] += b0 * gy[q]; cy[c1] += b1 * gy[q];
                        cx[c0] += b0 * gx[q]; cx[c1] += b1 * gx[q];
                    }
                    int r0 = tr0[y], r1 = tr1[y];
                    float a0 = ta0[y], a1 = ta1[y];
                    for (int c = 0; c < w; c++) {
                        goy[r0 * w + c] += a0 * cy[c]; goy[r1 * w + c] += a1 * cy[c];
                        gox[r0 * w + c] += a0 * cx[c]; gox[r1 * w + c] += a1 * cx[c];
                    }
                }
            }
        }
    }
    free(gy); free(gx); free(cy); free(cx);
    return NULL;
}

/* ------------------------------------------------------------------------------------------ entry points */

#define MAX_THREADS 256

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

static int clamp_threads(int threads, int n) {
    if (threads > MAX_THREADS) threads = MAX_THREADS;
    if (threads > n) threads = n;
    return threads < 1 ? 1 : threads;
}

/* out (B, J, H, W) of the module doc with the joint mixing wm (J, T); 0, or -1 where memory ran out */
int dw_forward(int B, int J, int H, int W, int h, int w, int D, const float *img, const float *off,
               const int32_t *dil, const int32_t *r0, const int32_t *r1, const float *ra0, const float *ra1,
               const int32_t *c0, const int32_t *c1, const float *cb0, const float *cb1, const float *wm,
               float *out, int threads) {
    Problem p = {B, J, H, W, h, w, D, img, off, dil, r0, r1, ra0, ra1, c0, c1, cb0, cb1};
    int n = B * H;
    threads = clamp_threads(threads, n);
    int T = D * J * 9;
    float *wmT = (float *)malloc(sizeof(float) * (size_t)T * J);  /* (T, J): a tap channel's joints side by side */
    if (!wmT) return -1;
    for (int jo = 0; jo < J; jo++)
        for (int t = 0; t < T; t++) wmT[(size_t)t * J + jo] = wm[(size_t)jo * T + t];
    FwdJob jobs[MAX_THREADS];
    for (int t = 0; t < threads; t++)
        jobs[t] = (FwdJob){&p, wmT, out, (int)((int64_t)n * t / threads), (int)((int64_t)n * (t + 1) / threads), 0};
    run_jobs(forward_rows, jobs, sizeof(FwdJob), threads);
    free(wmT);
    for (int t = 0; t < threads; t++)
        if (jobs[t].failed) return -1;
    return 0;
}

/* the samples S and the offsets' gradient g_off at the active pixels, given G (BwdJob); 0, or -1 where memory
 * ran out (the outputs are then incomplete) */
int dw_backward(int B, int J, int H, int W, int h, int w, int D, const float *img, const float *off,
                const int32_t *dil, const int32_t *r0, const int32_t *r1, const float *ra0, const float *ra1,
                const int32_t *c0, const int32_t *c1, const float *cb0, const float *cb1, const int32_t *ay,
                const int32_t *ax, const int32_t *cnt, int A, const float *G, float *S, float *g_off,
                int threads) {
    Problem p = {B, J, H, W, h, w, D, img, off, dil, r0, r1, ra0, ra1, c0, c1, cb0, cb1};
    int n = B * J;
    threads = clamp_threads(threads, n);
    BwdJob jobs[MAX_THREADS];
    for (int t = 0; t < threads; t++)
        jobs[t] = (BwdJob){&p, ay, ax, cnt, A, G, S, g_off, n * t / threads, n * (t + 1) / threads, 0};
    run_jobs(backward_tasks, jobs, sizeof(BwdJob), threads);
    for (int t = 0; t < threads; t++)
        if (jobs[t].failed) return -1;
    return 0;
}
