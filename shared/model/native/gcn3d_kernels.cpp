// Fused CPU kernels for 3D graph convolution (3DGC): k-nearest neighbours and the
// neighbour aggregation  out[b,i,c] = centre[b,i,c] + sum_s max_j relu(d_ij . u_sc) * f[b, nbr_ij, s*C + c].
//
// Plain C ABI (extern "C", raw pointers), loaded with ctypes by shared/model/native/__init__.py, so the build
// needs only a C++ compiler, no torch headers. Every tensor is row-major and contiguous except the
// support features, which are read with a row stride so that the output of the graph convolution's
// linear map (centre channels first, then S*C support channels) is used in place.
//
// Why fused: the straightforward formulation materialises B x N x K x S*C tensors (1.2 GB per layer at
// the paper's sizes). Here each (b, i) row keeps its running maximum in a small buffer and only the
// arg-max neighbour (uint8, K <= 255) is stored for the backward pass.
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>
#include <omp.h>

namespace {

// No fused multiply-add in the distances: d = (dx*dx + dy*dy) + dz*dz rounded after every operation is what
// plain tensor ops compute (torch's kernels, an exported ONNX graph), so every implementation finds the same
// neighbours, ties included. The aggregation below keeps -march=native's FMAs.
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")
template <typename T>
void knn_impl(const T* query, const T* ref, int64_t B, int64_t Nq, int64_t Nr, int64_t K, int exclude_self,
              int64_t* out, int threads) {
  // Squared distances from explicit differences (not |a|^2 + |b|^2 - 2ab): the same pair always gets the
  // same bits whichever level or batch it is computed in, so neighbour sets are reproducible.
#pragma omp parallel for schedule(static) num_threads(threads)
  for (int64_t r = 0; r < B * Nq; ++r) {
    const int64_t b = r / Nq, i = r % Nq;
    const T qx = query[r * 3], qy = query[r * 3 + 1], qz = query[r * 3 + 2];
    const T* rb = ref + b * Nr * 3;
    std::vector<T> best_d(K, std::numeric_limits<T>::infinity());
    std::vector<int64_t> best_i(K, -1);
    for (int64_t j = 0; j < Nr; ++j) {
      if (exclude_self && j == i) continue;
      const T dx = rb[j * 3] - qx, dy = rb[j * 3 + 1] - qy, dz = rb[j * 3 + 2] - qz;
      const T d = dx * dx + dy * dy + dz * dz;
      if (!(d < best_d[K - 1])) continue;  // strict: on ties the lower index, seen first, stays
      int64_t p = K - 1;
      while (p > 0 && d < best_d[p - 1]) {
        best_d[p] = best_d[p - 1];
        best_i[p] = best_i[p - 1];
        --p;
      }
      best_d[p] = d;
      best_i[p] = j;
    }
    std::memcpy(out + r * K, best_i.data(), K * sizeof(int64_t));
  }
}

#pragma GCC pop_options

// One neighbour's candidates for every (s, c): v = relu(d . u_sc) * f_sc (f = 1 without features), kept
// where larger than the running best. Separate instantiations keep the inner loop branch-free.
template <typename T, bool HasFeat, bool First>
inline void update_best(T dx, T dy, T dz, const T* u0, const T* u1, const T* u2, const T* f, int64_t SC,
                        uint8_t j, T* best, uint8_t* arg) {
  for (int64_t sc = 0; sc < SC; ++sc) {
    T t = dx * u0[sc] + dy * u1[sc] + dz * u2[sc];
    t = t > T(0) ? t : T(0);
    const T v = HasFeat ? t * f[sc] : t;
    if (First) {
      best[sc] = v;
      arg[sc] = 0;
    } else {
      const bool up = v > best[sc];
      best[sc] = up ? v : best[sc];
      arg[sc] = up ? j : arg[sc];
    }
  }
}

// feat == nullptr: surface convolution (f = 1). Otherwise feat points at the first support channel of
// row 0 and rows are feat_stride apart; centre (may be nullptr) likewise with the same stride.
template <typename T>
void aggregate_forward_impl(const T* dirs, const int64_t* nbr, const T* sup, const T* feat, const T* centre,
                            int64_t feat_stride, int64_t B, int64_t N, int64_t K, int64_t S, int64_t C,
                            T* out, uint8_t* argmax, int threads) {
  const int64_t SC = S * C;
  const T* u0 = sup;
  const T* u1 = sup + SC;
  const T* u2 = sup + 2 * SC;
#pragma omp parallel num_threads(threads)
  {
    std::vector<T> best(SC);
#pragma omp for schedule(static)
    for (int64_t r = 0; r < B * N; ++r) {
      const int64_t b = r / N;
      const T* d = dirs + r * K * 3;
      const int64_t* nb = nbr + r * K;
      uint8_t* arg = argmax + r * SC;
      for (int64_t j = 0; j < K; ++j) {
        const T dx = d[j * 3], dy = d[j * 3 + 1], dz = d[j * 3 + 2];
        const uint8_t jj = static_cast<uint8_t>(j);
        if (feat) {
          const T* f = feat + (b * N + nb[j]) * feat_stride;
          if (j == 0) update_best<T, true, true>(dx, dy, dz, u0, u1, u2, f, SC, jj, best.data(), arg);
          else update_best<T, true, false>(dx, dy, dz, u0, u1, u2, f, SC, jj, best.data(), arg);
        } else {
          if (j == 0) update_best<T, false, true>(dx, dy, dz, u0, u1, u2, nullptr, SC, jj, best.data(), arg);
          else update_best<T, false, false>(dx, dy, dz, u0, u1, u2, nullptr, SC, jj, best.data(), arg);
        }
      }
      T* o = out + r * C;
      const T* ce = centre ? centre + r * feat_stride : nullptr;
      for (int64_t c = 0; c < C; ++c) o[c] = ce ? ce[c] : T(0);
      for (int64_t s = 0; s < S; ++s) {
        const T* bs = best.data() + s * C;
        for (int64_t c = 0; c < C; ++c) o[c] += bs[c];
      }
    }
  }
}

// grad_feat / grad_centre: nullptr when not wanted; otherwise they point into one (B, N, feat_stride)
// buffer laid out like the forward's input (centre channels, then support channels). The kernel writes
// every entry of the rows it owns (zero, then accumulates), so the buffer may be uninitialised.
// Parallel over the batch: the neighbours of a point are in its own sample, so threads never write the
// same row; the support-direction gradient is accumulated per thread and summed at the end.
template <typename T>
void aggregate_backward_impl(const T* dirs, const int64_t* nbr, const T* sup, const T* feat,
                             int64_t feat_stride, int64_t B, int64_t N, int64_t K, int64_t S, int64_t C,
                             const T* grad_out, const uint8_t* argmax, T* grad_centre, T* grad_feat,
                             T* grad_sup, int threads) {
  const int64_t SC = S * C;
  const T* u0 = sup;
  const T* u1 = sup + SC;
  const T* u2 = sup + 2 * SC;
  const int nt = threads < 1 ? 1 : threads;
  std::vector<T> partial(static_cast<size_t>(nt) * 3 * SC, T(0));
#pragma omp parallel num_threads(nt)
  {
    T* gs = partial.data() + static_cast<size_t>(omp_get_thread_num()) * 3 * SC;
#pragma omp for schedule(static)
    for (int64_t b = 0; b < B; ++b) {
      if (grad_feat) {
        for (int64_t i = 0; i < N; ++i) std::memset(grad_feat + (b * N + i) * feat_stride, 0, SC * sizeof(T));
      }
      if (grad_centre) {
        for (int64_t i = 0; i < N; ++i)
          std::memcpy(grad_centre + (b * N + i) * feat_stride, grad_out + (b * N + i) * C, C * sizeof(T));
      }
      for (int64_t i = 0; i < N; ++i) {
        const int64_t r = b * N + i;
        const T* d = dirs + r * K * 3;
        const int64_t* nb = nbr + r * K;
        const uint8_t* a = argmax + r * SC;
        const T* g = grad_out + r * C;
        for (int64_t s = 0; s < S; ++s) {
          for (int64_t c = 0; c < C; ++c) {
            const int64_t sc = s * C + c;
            const int64_t j = a[sc];
            const T dx = d[j * 3], dy = d[j * 3 + 1], dz = d[j * 3 + 2];
            const T t = dx * u0[sc] + dy * u1[sc] + dz * u2[sc];
            if (!(t > T(0))) continue;  // relu inactive: no gradient to the feature or the support
            const T gg = g[c];
            T w = gg;
            if (feat) {
              const int64_t row = b * N + nb[j];
              w = gg * feat[row * feat_stride + sc];
              if (grad_feat) grad_feat[row * feat_stride + sc] += gg * t;
            }
            gs[sc] += w * dx;
            gs[SC + sc] += w * dy;
            gs[2 * SC + sc] += w * dz;
          }
        }
      }
    }
  }
  for (int64_t e = 0; e < 3 * SC; ++e) {
    T acc = T(0);
    for (int t = 0; t < nt; ++t) acc += partial[static_cast<size_t>(t) * 3 * SC + e];
    grad_sup[e] = acc;
  }
}

}  // namespace

extern "C" {

int fsnet_kernels_abi_version() { return 1; }

#define FSNET_DEFINE(SUFFIX, T)                                                                               \
  void fsnet_knn_##SUFFIX(const T* query, const T* ref, int64_t B, int64_t Nq, int64_t Nr, int64_t K,         \
                          int exclude_self, int64_t* out, int threads) {                                      \
    knn_impl<T>(query, ref, B, Nq, Nr, K, exclude_self, out, threads);                                        \
  }                                                                                                           \
  void fsnet_gcn_forward_##SUFFIX(const T* dirs, const int64_t* nbr, const T* sup, const T* feat,             \
                                  const T* centre, int64_t feat_stride, int64_t B, int64_t N, int64_t K,      \
                                  int64_t S, int64_t C, T* out, uint8_t* argmax, int threads) {               \
    aggregate_forward_impl<T>(dirs, nbr, sup, feat, centre, feat_stride, B, N, K, S, C, out, argmax,          \
                              threads);                                                                       \
  }                                                                                                           \
  void fsnet_gcn_backward_##SUFFIX(const T* dirs, const int64_t* nbr, const T* sup, const T* feat,            \
                                   int64_t feat_stride, int64_t B, int64_t N, int64_t K, int64_t S,           \
                                   int64_t C, const T* grad_out, const uint8_t* argmax, T* grad_centre,       \
                                   T* grad_feat, T* grad_sup, int threads) {                                  \
    aggregate_backward_impl<T>(dirs, nbr, sup, feat, feat_stride, B, N, K, S, C, grad_out, argmax,            \
                               grad_centre, grad_feat, grad_sup, threads);                                    \
  }

FSNET_DEFINE(f32, float)
FSNET_DEFINE(f64, double)

}  // extern "C"
