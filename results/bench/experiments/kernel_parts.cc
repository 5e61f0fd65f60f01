// Where the fit kernel's time goes (issue 15): times each part of jaxswarm/kernels/paper_fit.cc
// on the paper's 9x9 shapes (D = 243 inputs, H = 167 hidden, a full 60-sample memory), one core,
// with denormals flushed as XLA's CPU threads run it. Build and run from the repository root:
//
//   I=$(python -c "import jax; print(jax.ffi.include_dir())")
//   c++ -O3 -march=native -fno-math-errno -fopenmp-simd -std=c++17 -I$I \
//       results/bench/experiments/kernel_parts.cc -o /tmp/kernel_parts && taskset -c 1 /tmp/kernel_parts
#include <xmmintrin.h>

#include <chrono>
#include <cstdio>
#include <random>

#include "../../../jaxswarm/kernels/paper_fit.cc"

template <class F>
double us_per_call(F f, int repeats) {
  for (int i = 0; i < 100; ++i) f();
  auto start = std::chrono::steady_clock::now();
  for (int r = 0; r < repeats; ++r) f();
  auto end = std::chrono::steady_clock::now();
  return std::chrono::duration<double, std::micro>(end - start).count() / repeats;
}

int main() {
  _mm_setcsr(_mm_getcsr() | 0x8040);  // FTZ and DAZ, as in XLA's threads
  const int64_t D = 243, H = 167, N = 60;
  std::mt19937 rng(0);
  std::uniform_real_distribution<float> u(-0.1f, 0.1f);
  std::vector<float> w1(D * H), b1(H), w2(H * kA), b2(kA), nw1(D * H), nb1(H), nw2(H * kA), nb2(kA);
  for (auto& x : w1) x = u(rng);
  for (auto& x : w2) x = u(rng);
  std::vector<uint8_t> obs(N * D), next_obs(N * D), terminal(N, 0);
  for (auto& x : obs) x = rng() % 5 < 2;
  for (auto& x : next_obs) x = rng() % 5 < 2;
  std::vector<int32_t> action(N);
  std::vector<float> reward(N);
  for (int i = 0; i < N; ++i) action[i] = rng() % kA, reward[i] = u(rng);
  Shapes s{1, D, H, N};
  Params prm{0.9f, 0.1f, 1e-7f, 2, true, true, true, 0};
  Work w;
  w.x.resize(N * D), w.xn.resize(N * D), w.wf.resize(kA * D), w.bf.resize(kA);
  w.w2t.resize(kA * H), w.g.resize(kA * D), w.dw2t.resize(kA * H), w.grad.resize(kA * H);
  w.p.resize(N * kA), w.y.resize(N * kA), w.dz.resize(N * kA);
  for (auto& x : w.dz) x = u(rng);
  Net net{w1.data(), b1.data(), w2.data(), b2.data(), nw1.data(), nb1.data(), nw2.data(), nb2.data()};
  const auto* ob = reinterpret_cast<const bool*>(obs.data());
  const auto* nob = reinterpret_cast<const bool*>(next_obs.data());
  const auto* term = reinterpret_cast<const bool*>(terminal.data());
  std::printf("whole fit (2 epochs)   %6.1f us\n", us_per_call([&] {
    fit_one(net, ob, nob, action.data(), reward.data(), term, N, 0.9f, 1e-3f, s, prm, w);
  }, 5000));
  std::printf("inputs to float (x2)   %6.1f us\n", us_per_call([&] {
    to_float(obs.data(), N * D, w.x.data());
    to_float(next_obs.data(), N * D, w.xn.data());
  }, 20000));
  std::printf("fold W1 W2             %6.1f us\n", us_per_call([&] { fold(net, s, w); }, 20000));
  std::printf("forward, 60 samples    %6.1f us\n",
              us_per_call([&] { forward(w.x.data(), N, s, w, true, w.p.data()); }, 20000));
  std::printf("G = X^T dZ             %6.1f us\n",
              us_per_call([&] { x_t_dz(w.x.data(), w.dz.data(), N, D, w.g.data()); }, 20000));
  for (auto& x : w.g) x = u(rng) * 1e-3f;
  std::printf("W1 pass                %6.1f us\n", us_per_call([&] {
    w1_pass(net.w1, net.nw1, w.g.data(), w.w2t.data(), w.dw2t.data(), D, H, prm, -1e-3f);
  }, 5000));
  // the same elementwise RMSprop without its sqrt and divide: what those two cost
  std::vector<float> wf(D * H, 0.01f), nu(D * H, 1e-4f), g(D * H, 1e-3f);
  std::printf("RMSprop of W1          %6.1f us\n", us_per_call([&] {
    rms_update(wf.data(), nu.data(), g.data(), D * H, prm, -1e-3f);
  }, 5000));
  std::printf("  without sqrt, divide %6.1f us\n", us_per_call([&] {
    float* __restrict a = wf.data();
    float* __restrict v = nu.data();
    const float* __restrict b = g.data();
#pragma omp simd
    for (int64_t k = 0; k < D * H; ++k) {
      const float m = 0.1f * (b[k] * b[k]) + 0.9f * v[k];
      v[k] = m;
      a[k] += -1e-3f * (b[k] * (m + 1e-7f));
    }
  }, 5000));
  return 0;
}
