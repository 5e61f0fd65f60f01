// The paper learner's fit after one action, as one XLA FFI kernel (jaxswarm.core.fit_kernel).
//
// One call per network: the targets of the whole replay memory from the network before the
// fit, then `epochs` full-batch RMSprop steps on the masked mean squared error, exactly the
// computation of jaxswarm.core.paper.fit with forward = "folded" (memory_size <= batch_size), in
// one loop nest instead of about 66 XLA kernels. The network is Dense(H, linear) ->
// Dense(A) -> softmax | linear; its hidden layer is linear, so every forward pass runs through
// the folded affine map Wf = W1 W2 (D x A), bf = b1 W2 + b2, and the gradients are
//   G = X^T dZ (D x A), dW1 = G W2^T (rank A), db1 = W2 dbf, dW2 = W1^T G + b1 dbf^T, db2 = dbf.
// Per epoch W1 (D x H) is read twice: one pass forms dW2 from the old W1 and updates W1 and
// its RMSprop moment with dW1 from the old W2 (w1_pass), one forms the next epoch's fold. The
// targets' forward pass of the inputs is the first epoch's own (when the fit sees the same
// inputs), and a row of W1 whose input no valid sample sets skips its sqrt and divide.
//
// Leading dimensions of every operand are a batch (vmap_method = "broadcast_all"): the kernel
// loops over it. Reductions run in a fixed order, so a build gives the same bits on every call;
// the rounding differs from XLA's (another summation order): the Python tests bound it.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "xla/ffi/api/ffi.h"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif

namespace ffi = xla::ffi;

namespace {

constexpr int kA = 4;  // actions

struct Shapes {
  int64_t batch, d, h, n;
};

// y[0..A) = sum_k x[k] * rows[a][k]  for A rows of length len, accumulated per action.
inline void dot4(const float* __restrict x, const float* __restrict r0, const float* __restrict r1,
                 const float* __restrict r2, const float* __restrict r3, int64_t len, float* out) {
  float s0 = 0.f, s1 = 0.f, s2 = 0.f, s3 = 0.f;
#pragma omp simd reduction(+ : s0, s1, s2, s3)
  for (int64_t k = 0; k < len; ++k) {
    s0 += x[k] * r0[k];
    s1 += x[k] * r1[k];
    s2 += x[k] * r2[k];
    s3 += x[k] * r3[k];
  }
  out[0] = s0;
  out[1] = s1;
  out[2] = s2;
  out[3] = s3;
}

#if defined(__AVX2__) && defined(__FMA__)
// lanes [0, n) of a vector of 8 set (n in 1..8), for the masked tail of a row
inline __m256i tail_mask(int64_t n) {
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(n)), lane);
}

inline float hsum(__m256 v) {
  __m128 x = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  x = _mm_add_ps(x, _mm_movehl_ps(x, x));
  x = _mm_add_ss(x, _mm_movehdup_ps(x));
  return _mm_cvtss_f32(x);
}
#endif

// out[i * out_row + a * out_a] = sum_k m[i * stride + k] t[a * len + k] for rows i < rows:
// the fold (m = W1, t = W2^T) and the forward passes (m = X, t = Wf^T). Two rows at a time,
// so each load of t serves two rows.
void rows_dot4(const float* __restrict m, int64_t rows, int64_t stride, int64_t len,
               const float* __restrict t, float* __restrict out, int64_t out_row, int64_t out_a) {
  int64_t i = 0;
#if defined(__AVX2__) && defined(__FMA__)
  const int64_t full = len / 8 * 8;
  const __m256i mask = tail_mask(len - full);
  for (; i + 2 <= rows; i += 2) {
    const float* r0 = m + i * stride;
    const float* r1 = r0 + stride;
    __m256 acc[2][kA];
    for (int a = 0; a < kA; ++a) acc[0][a] = acc[1][a] = _mm256_setzero_ps();
    for (int64_t k = 0; k < full; k += 8) {
      const __m256 x0 = _mm256_loadu_ps(r0 + k), x1 = _mm256_loadu_ps(r1 + k);
      for (int a = 0; a < kA; ++a) {
        const __m256 ta = _mm256_loadu_ps(t + a * len + k);
        acc[0][a] = _mm256_fmadd_ps(x0, ta, acc[0][a]);
        acc[1][a] = _mm256_fmadd_ps(x1, ta, acc[1][a]);
      }
    }
    if (full < len) {
      const __m256 x0 = _mm256_maskload_ps(r0 + full, mask);
      const __m256 x1 = _mm256_maskload_ps(r1 + full, mask);
      for (int a = 0; a < kA; ++a) {
        const __m256 ta = _mm256_maskload_ps(t + a * len + full, mask);
        acc[0][a] = _mm256_fmadd_ps(x0, ta, acc[0][a]);
        acc[1][a] = _mm256_fmadd_ps(x1, ta, acc[1][a]);
      }
    }
    for (int a = 0; a < kA; ++a) {
      out[i * out_row + a * out_a] = hsum(acc[0][a]);
      out[(i + 1) * out_row + a * out_a] = hsum(acc[1][a]);
    }
  }
#endif
  for (; i < rows; ++i) {
    float y[kA];
    dot4(m + i * stride, t, t + len, t + 2 * len, t + 3 * len, len, y);
    for (int a = 0; a < kA; ++a) out[i * out_row + a * out_a] = y[a];
  }
}

// out[k] = in[k] for 0/1 bytes, as float.
inline void to_float(const uint8_t* __restrict in, int64_t count, float* __restrict out) {
#pragma omp simd
  for (int64_t k = 0; k < count; ++k) out[k] = static_cast<float>(in[k]);
}

// G^T (A, D): g[a][k] = sum_r dz[r][a] x[r][k] over the first n rows, 8 columns at a time with
// the A accumulators in registers.
void x_t_dz(const float* __restrict x, const float* __restrict dz, int64_t n, int64_t d,
            float* __restrict g) {
  constexpr int kW = 8;
  int64_t k0 = 0;
  for (; k0 + kW <= d; k0 += kW) {
    float s[kA][kW] = {};
    for (int64_t r = 0; r < n; ++r) {
      const float* xr = x + r * d + k0;
      for (int a = 0; a < kA; ++a) {
        const float c = dz[r * kA + a];
#pragma omp simd
        for (int j = 0; j < kW; ++j) s[a][j] += c * xr[j];
      }
    }
    for (int a = 0; a < kA; ++a)
      for (int j = 0; j < kW; ++j) g[a * d + k0 + j] = s[a][j];
  }
  for (; k0 < d; ++k0) {
    float s[kA] = {};
    for (int64_t r = 0; r < n; ++r)
      for (int a = 0; a < kA; ++a) s[a] += dz[r * kA + a] * x[r * d + k0];
    for (int a = 0; a < kA; ++a) g[a * d + k0] = s[a];
  }
}

struct Net {
  float* w1;   // (D, H)
  float* b1;   // (H,)
  float* w2;   // (H, A)
  float* b2;   // (A,)
  float* nw1;  // RMSprop moments, same shapes
  float* nb1;
  float* nw2;
  float* nb2;
};

struct Work {
  std::vector<float> x, xn;      // (N, D) inputs as float: fit input, next inputs
  std::vector<float> wf;         // (A, D) the fold, transposed
  std::vector<float> bf;         // (A,)
  std::vector<float> w2t;        // (A, H) W2 transposed (before the epoch's update)
  std::vector<float> g;          // (A, D) G = X^T dZ, transposed
  std::vector<float> dw2t;       // (A, H)
  std::vector<float> grad;       // (H * A,) a small layer's gradient
  std::vector<float> p, y, dz;   // (N, A)
};

inline void head(const float* z, float* p, bool softmax) {
  if (!softmax) {
    for (int a = 0; a < kA; ++a) p[a] = z[a];
    return;
  }
  float m = std::max(std::max(z[0], z[1]), std::max(z[2], z[3]));
  float e[kA], s = 0.f;
  for (int a = 0; a < kA; ++a) {
    e[a] = std::exp(z[a] - m);
    s += e[a];
  }
  for (int a = 0; a < kA; ++a) p[a] = e[a] / s;
}

// W2^T (A, H) from W2 (H, A)
void transpose_w2(const float* w2, int64_t h, float* w2t) {
  for (int a = 0; a < kA; ++a)
    for (int64_t k = 0; k < h; ++k) w2t[a * h + k] = w2[k * kA + a];
}

// bf = b1 W2 + b2, with w.w2t holding W2^T
void fold_bias(const Net& net, int64_t h, Work& w) {
  const float* t = w.w2t.data();
  float out[kA];
  dot4(net.b1, t, t + h, t + 2 * h, t + 3 * h, h, out);
  for (int a = 0; a < kA; ++a) w.bf[a] = out[a] + net.b2[a];
}

// Wf^T (A, D) = (W1 W2)^T and bf, from W1, W2 (W2^T into w.w2t)
void fold(const Net& net, const Shapes& s, Work& w) {
  transpose_w2(net.w2, s.h, w.w2t.data());
  rows_dot4(net.w1, s.d, s.h, s.h, w.w2t.data(), w.wf.data(), 1, s.d);
  fold_bias(net, s.h, w);
}

// q (n, A) = head(x Wf + bf) for n rows of x (n, D).
void forward(const float* x, int64_t n, const Shapes& s, const Work& w, bool softmax, float* q) {
  rows_dot4(x, n, s.d, s.d, w.wf.data(), q, kA, 1);
  for (int64_t r = 0; r < n; ++r) {
    float z[kA];
    for (int a = 0; a < kA; ++a) z[a] = q[r * kA + a] + w.bf[a];
    head(z, q + r * kA, softmax);
  }
}

struct Params {
  float rho, one_minus_rho, eps;
  int64_t epochs;
  bool softmax, target_max, terminal_targets;
  int64_t zero_channel_of;  // > 0: zero input channel 2 of this many channels in the fit
};

// RMSprop as optax.rmsprop(lr, decay=rho, eps, eps_in_sqrt=False), in its operation order:
// nu <- (1 - rho) g^2 + rho nu, w <- w + (-lr) (g / (sqrt(nu) + eps)).
void rms_update(float* __restrict w, float* __restrict nu, const float* __restrict g, int64_t n,
                const Params& prm, float neg_lr) {
  const float rho = prm.rho, omr = prm.one_minus_rho, eps = prm.eps;
#pragma omp simd
  for (int64_t k = 0; k < n; ++k) {
    const float v = omr * (g[k] * g[k]) + rho * nu[k];
    nu[k] = v;
    w[k] += neg_lr * (g[k] / (std::sqrt(v) + eps));
  }
}

// One pass over W1 (D, H) and its moment: dW2^T (A, H) += G^T W1 from the old W1 (into dw2t,
// which holds dbf b1^T), and the RMSprop update with dW1 = G W2^T from the old W2 (w2t (A, H)).
// g (A, D) is G^T. An input no valid sample sets has a zero gradient row: its weights stay
// (w + -0 is w) and its moment decays (rho nu + (1 - rho) 0 is rho nu), the same numbers
// without the sqrt and the divide. The live rows go two at a time, so that each load and store
// of W2^T and of the dW2^T accumulators serves two rows; the accumulators still take the rows
// in order, so the sums are those of one row at a time bit for bit.
inline bool zero_row(const float* g, int64_t d, int64_t i) {
  return g[i] == 0.f && g[d + i] == 0.f && g[2 * d + i] == 0.f && g[3 * d + i] == 0.f;
}

void w1_pass(float* __restrict w1, float* __restrict nw1, const float* __restrict g,
             const float* __restrict w2t, float* __restrict dw2t, int64_t d, int64_t h,
             const Params& prm, float neg_lr) {
  const float rho = prm.rho, omr = prm.one_minus_rho, eps = prm.eps;
  const float* t0 = w2t;
  const float* t1 = t0 + h;
  const float* t2 = t1 + h;
  const float* t3 = t2 + h;
  float* a0 = dw2t;
  float* a1 = a0 + h;
  float* a2 = a1 + h;
  float* a3 = a2 + h;
  auto decay = [&](int64_t i) {
    float* nrow = nw1 + i * h;
#pragma omp simd
    for (int64_t k = 0; k < h; ++k) nrow[k] = rho * nrow[k];
  };
  int64_t i = 0;
  while (i < d) {
    if (zero_row(g, d, i)) {
      decay(i++);
      continue;
    }
    int64_t j = i + 1;  // the next live row; the zero rows between decay first
    while (j < d && zero_row(g, d, j)) decay(j++);
    float* ra = w1 + i * h;
    float* na = nw1 + i * h;
    const float p0 = g[i], p1 = g[d + i], p2 = g[2 * d + i], p3 = g[3 * d + i];
    if (j == d) {  // the last live row, alone
#pragma omp simd
      for (int64_t k = 0; k < h; ++k) {
        const float old = ra[k];
        a0[k] += p0 * old;
        a1[k] += p1 * old;
        a2[k] += p2 * old;
        a3[k] += p3 * old;
        const float grad = p0 * t0[k] + p1 * t1[k] + p2 * t2[k] + p3 * t3[k];
        const float v = omr * (grad * grad) + rho * na[k];
        na[k] = v;
        ra[k] = old + neg_lr * (grad / (std::sqrt(v) + eps));
      }
      break;
    }
    float* rb = w1 + j * h;
    float* nb = nw1 + j * h;
    const float q0 = g[j], q1 = g[d + j], q2 = g[2 * d + j], q3 = g[3 * d + j];
#pragma omp simd
    for (int64_t k = 0; k < h; ++k) {
      const float oa = ra[k], ob = rb[k];
      const float x0 = t0[k], x1 = t1[k], x2 = t2[k], x3 = t3[k];
      float s0 = a0[k], s1 = a1[k], s2 = a2[k], s3 = a3[k];
      s0 += p0 * oa;
      s1 += p1 * oa;
      s2 += p2 * oa;
      s3 += p3 * oa;
      a0[k] = s0 + q0 * ob;
      a1[k] = s1 + q1 * ob;
      a2[k] = s2 + q2 * ob;
      a3[k] = s3 + q3 * ob;
      const float ga = p0 * x0 + p1 * x1 + p2 * x2 + p3 * x3;
      const float gb = q0 * x0 + q1 * x1 + q2 * x2 + q3 * x3;
      const float va = omr * (ga * ga) + rho * na[k];
      const float vb = omr * (gb * gb) + rho * nb[k];
      na[k] = va;
      nb[k] = vb;
      ra[k] = oa + neg_lr * (ga / (std::sqrt(va) + eps));
      rb[k] = ob + neg_lr * (gb / (std::sqrt(vb) + eps));
    }
    i = j + 1;
  }
}

// One network's fit; returns the loss of the last epoch.
float fit_one(const Net& net, const bool* obs, const bool* next_obs, const int32_t* action,
              const float* reward, const bool* terminal, int32_t size, float gamma, float lr,
              const Shapes& s, const Params& prm, Work& w) {
  const int64_t n = s.n, d = s.d, h = s.h;
  to_float(reinterpret_cast<const uint8_t*>(obs), n * d, w.x.data());
  to_float(reinterpret_cast<const uint8_t*>(next_obs), n * d, w.xn.data());
  fold(net, s, w);
  // targets from the inputs as acted on (the visitable channel included)
  std::vector<float>& qn = w.dz;  // scratch: q of the next inputs
  forward(w.x.data(), n, s, w, prm.softmax, w.p.data());
  std::copy(w.p.begin(), w.p.end(), w.y.begin());
  forward(w.xn.data(), n, s, w, prm.softmax, qn.data());
  for (int64_t r = 0; r < n; ++r) {
    const float* q = qn.data() + r * kA;
    float best;
    if (prm.target_max) {
      best = std::max(std::max(q[0], q[1]), std::max(q[2], q[3]));
    } else {  // the index of the first maximum, as jnp.argmax
      int arg = 0;
      for (int a = 1; a < kA; ++a)
        if (q[a] > q[arg]) arg = a;
      best = static_cast<float>(arg);
    }
    float discounted = gamma * best;
    if (prm.terminal_targets && terminal[r]) discounted = 0.f;
    const int32_t act = action[r];
    if (act >= 0 && act < kA) w.y[r * kA + act] = reward[r] + discounted;
  }
  if (prm.zero_channel_of > 0) {  // the fit alone sees zeros in the visitable channel
    for (int64_t r = 0; r < n; ++r)
      for (int64_t k = 2; k < d; k += prm.zero_channel_of) w.x[r * d + k] = 0.f;
  }
  const int64_t valid = std::min<int64_t>(std::max<int32_t>(size, 0), n);
  const float denom = std::max(static_cast<float>(valid), 1.f);
  const float neg_lr = -lr;
  float loss = 0.f;
  for (int64_t epoch = 0; epoch < prm.epochs; ++epoch) {
    // the first epoch's forward is the targets' own when the fit sees the same inputs
    if (epoch > 0 || prm.zero_channel_of > 0) forward(w.x.data(), n, s, w, prm.softmax, w.p.data());
    // the masked mean squared error and dL/dz of the valid rows (the others weigh 0)
    float total = 0.f;
    std::fill(w.dz.begin(), w.dz.end(), 0.f);
    for (int64_t r = 0; r < valid; ++r) {
      const float* p = w.p.data() + r * kA;
      const float* y = w.y.data() + r * kA;
      float dp[kA], se = 0.f;
      for (int a = 0; a < kA; ++a) {
        const float e = p[a] - y[a];
        se += e * e;
        dp[a] = 2.f * e / (kA * denom);
      }
      total += se / kA;
      float* dz = w.dz.data() + r * kA;
      if (prm.softmax) {
        float dot = 0.f;
        for (int a = 0; a < kA; ++a) dot += dp[a] * p[a];
        for (int a = 0; a < kA; ++a) dz[a] = p[a] * (dp[a] - dot);
      } else {
        for (int a = 0; a < kA; ++a) dz[a] = dp[a];
      }
    }
    loss = total / denom;
    // G^T (A, D) = dZ^T X, dbf = sum dZ
    float dbf[kA] = {0.f, 0.f, 0.f, 0.f};
    for (int64_t r = 0; r < valid; ++r)
      for (int a = 0; a < kA; ++a) dbf[a] += w.dz[r * kA + a];
    x_t_dz(w.x.data(), w.dz.data(), valid, d, w.g.data());
    // dW2^T = G^T W1 + dbf b1^T: its bias part from the old b1, the rest in the W1 pass
    for (int a = 0; a < kA; ++a)
      for (int64_t k = 0; k < h; ++k) w.dw2t[a * h + k] = dbf[a] * net.b1[k];
    // db1 = W2 dbf with the old W2, then the biases' updates
    float* grad = w.grad.data();
    for (int64_t k = 0; k < h; ++k) {
      const float* w2 = net.w2 + k * kA;
      grad[k] = dbf[0] * w2[0] + dbf[1] * w2[1] + dbf[2] * w2[2] + dbf[3] * w2[3];
    }
    rms_update(net.b1, net.nb1, grad, h, prm, neg_lr);
    rms_update(net.b2, net.nb2, dbf, kA, prm, neg_lr);
    w1_pass(net.w1, net.nw1, w.g.data(), w.w2t.data(), w.dw2t.data(), d, h, prm, neg_lr);
    // W2 last (its old value fed dW1 and db1)
    for (int64_t k = 0; k < h; ++k)
      for (int a = 0; a < kA; ++a) grad[k * kA + a] = w.dw2t[a * h + k];
    rms_update(net.w2, net.nw2, grad, h * kA, prm, neg_lr);
    if (epoch + 1 < prm.epochs) fold(net, s, w);  // the next epoch's map
  }
  return loss;
}

void copy_in(const ffi::AnyBuffer& in, ffi::Result<ffi::AnyBuffer>& out) {
  if (in.untyped_data() != out->untyped_data())
    std::memcpy(out->untyped_data(), in.untyped_data(), in.size_bytes());
}

ffi::Error PaperFitImpl(ffi::AnyBuffer w1, ffi::AnyBuffer b1, ffi::AnyBuffer w2,
                        ffi::AnyBuffer b2, ffi::AnyBuffer nw1, ffi::AnyBuffer nb1,
                        ffi::AnyBuffer nw2, ffi::AnyBuffer nb2, ffi::Buffer<ffi::PRED> obs,
                        ffi::Buffer<ffi::PRED> next_obs, ffi::Buffer<ffi::S32> action,
                        ffi::Buffer<ffi::F32> reward, ffi::Buffer<ffi::PRED> terminal,
                        ffi::Buffer<ffi::S32> size, ffi::Buffer<ffi::F32> gamma,
                        ffi::Buffer<ffi::F32> lr, ffi::Result<ffi::AnyBuffer> w1_out,
                        ffi::Result<ffi::AnyBuffer> b1_out, ffi::Result<ffi::AnyBuffer> w2_out,
                        ffi::Result<ffi::AnyBuffer> b2_out, ffi::Result<ffi::AnyBuffer> nw1_out,
                        ffi::Result<ffi::AnyBuffer> nb1_out, ffi::Result<ffi::AnyBuffer> nw2_out,
                        ffi::Result<ffi::AnyBuffer> nb2_out, ffi::ResultBuffer<ffi::F32> loss,
                        float rho, float one_minus_rho, float eps, int64_t epochs, bool softmax,
                        bool target_max, bool terminal_targets, int64_t zero_channel_of) {
  auto dims = w1.dimensions();
  auto adims = action.dimensions();
  if (dims.size() < 2 || adims.size() < 1)
    return ffi::Error::InvalidArgument("paper_fit: W1 must be (..., D, H), action (..., N)");
  Shapes s;
  s.d = dims[dims.size() - 2];
  s.h = dims[dims.size() - 1];
  s.n = adims[adims.size() - 1];
  s.batch = static_cast<int64_t>(w1.element_count()) / (s.d * s.h);
  if (w2.element_count() != static_cast<size_t>(s.batch * s.h * kA) ||
      obs.element_count() != static_cast<size_t>(s.batch * s.n * s.d) ||
      size.element_count() != static_cast<size_t>(s.batch))
    return ffi::Error::InvalidArgument("paper_fit: operand shapes do not agree");
  copy_in(w1, w1_out);
  copy_in(b1, b1_out);
  copy_in(w2, w2_out);
  copy_in(b2, b2_out);
  copy_in(nw1, nw1_out);
  copy_in(nb1, nb1_out);
  copy_in(nw2, nw2_out);
  copy_in(nb2, nb2_out);
  Params prm{rho, one_minus_rho, eps, epochs, softmax, target_max, terminal_targets,
             zero_channel_of};
  // scratch, kept per thread between calls (no allocation once it has grown to the shapes)
  thread_local Work w;
  w.x.resize(s.n * s.d);
  w.xn.resize(s.n * s.d);
  w.wf.resize(kA * s.d);
  w.bf.resize(kA);
  w.w2t.resize(kA * s.h);
  w.g.resize(kA * s.d);
  w.dw2t.resize(kA * s.h);
  w.grad.resize(kA * s.h);
  w.p.resize(s.n * kA);
  w.y.resize(s.n * kA);
  w.dz.resize(s.n * kA);
  for (int64_t b = 0; b < s.batch; ++b) {
    Net net{w1_out->typed_data<float>() + b * s.d * s.h, b1_out->typed_data<float>() + b * s.h,
            w2_out->typed_data<float>() + b * s.h * kA,  b2_out->typed_data<float>() + b * kA,
            nw1_out->typed_data<float>() + b * s.d * s.h, nb1_out->typed_data<float>() + b * s.h,
            nw2_out->typed_data<float>() + b * s.h * kA, nb2_out->typed_data<float>() + b * kA};
    loss->typed_data()[b] =
        fit_one(net, obs.typed_data() + b * s.n * s.d, next_obs.typed_data() + b * s.n * s.d,
                action.typed_data() + b * s.n, reward.typed_data() + b * s.n,
                terminal.typed_data() + b * s.n, size.typed_data()[b], gamma.typed_data()[b],
                lr.typed_data()[b], s, prm, w);
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxswarmPaperFit, PaperFitImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::AnyBuffer>()  // w1
                                  .Arg<ffi::AnyBuffer>()  // b1
                                  .Arg<ffi::AnyBuffer>()  // w2
                                  .Arg<ffi::AnyBuffer>()  // b2
                                  .Arg<ffi::AnyBuffer>()  // nu w1
                                  .Arg<ffi::AnyBuffer>()  // nu b1
                                  .Arg<ffi::AnyBuffer>()  // nu w2
                                  .Arg<ffi::AnyBuffer>()  // nu b2
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // obs
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // next_obs
                                  .Arg<ffi::Buffer<ffi::S32>>()   // action
                                  .Arg<ffi::Buffer<ffi::F32>>()   // reward
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // terminal
                                  .Arg<ffi::Buffer<ffi::S32>>()   // size
                                  .Arg<ffi::Buffer<ffi::F32>>()   // gamma
                                  .Arg<ffi::Buffer<ffi::F32>>()   // learning rate
                                  .Ret<ffi::AnyBuffer>()
                                  .Ret<ffi::AnyBuffer>()
                                  .Ret<ffi::AnyBuffer>()
                                  .Ret<ffi::AnyBuffer>()
                                  .Ret<ffi::AnyBuffer>()
                                  .Ret<ffi::AnyBuffer>()
                                  .Ret<ffi::AnyBuffer>()
                                  .Ret<ffi::AnyBuffer>()
                                  .Ret<ffi::Buffer<ffi::F32>>()  // loss
                                  .Attr<float>("rho")
                                  .Attr<float>("one_minus_rho")
                                  .Attr<float>("eps")
                                  .Attr<int64_t>("epochs")
                                  .Attr<bool>("softmax")
                                  .Attr<bool>("target_max")
                                  .Attr<bool>("terminal_targets")
                                  .Attr<int64_t>("zero_channel_of"));
