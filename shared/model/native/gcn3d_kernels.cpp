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
#include <algorithm>
#include <cstring>
#include <limits>
#include <type_traits>
#include <vector>
#include <omp.h>
#if defined(__AVX__)
#include <immintrin.h>
#endif

namespace {

// 32-byte vectors in GCC's vector extensions (AVX2 registers under -march=native, pairs of SSE registers
// elsewhere): W lanes of T, and integer lanes of the same width for masks and neighbour numbers. Loads and
// stores go through memcpy, so no pointer needs more than T's alignment.
template <typename T>
struct Simd;
template <>
struct Simd<float> {
  typedef float V __attribute__((vector_size(32)));
  typedef int32_t L;
  typedef L I __attribute__((vector_size(32)));
  typedef uint8_t U8 __attribute__((vector_size(8)));
  static constexpr int W = 8;
};
template <>
struct Simd<double> {
  typedef double V __attribute__((vector_size(32)));
  typedef int64_t L;
  typedef L I __attribute__((vector_size(32)));
  typedef uint8_t U8 __attribute__((vector_size(4)));
  static constexpr int W = 4;
};

template <typename V, typename T>
inline V load(const T* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

template <typename V, typename T>
inline void store(T* p, V v) {
  std::memcpy(p, &v, sizeof v);
}

// The indices j in [from, to) with dist[j] < bound, in order, written to near; returns how many. Without a
// branch per index: a mispredicted one per point was most of the kNN's time.
template <typename T>
inline int64_t pack_nearer_scalar(const T* dist, int64_t from, int64_t to, T bound, int32_t* near) {
  int64_t n = 0;
  for (int64_t j = from; j < to; ++j) {
    near[n] = static_cast<int32_t>(j);
    n += dist[j] < bound;
  }
  return n;
}

template <typename T>
inline int64_t pack_nearer(const T* dist, int64_t from, int64_t to, T bound, int32_t* near) {
  return pack_nearer_scalar(dist, from, to, bound, near);
}

#if defined(__AVX2__)
// Eight float lanes at a time: the comparison's bit mask picks from a table the permutation that moves the
// selected lanes' indices to the front (a left-pack); the indices are stored whole and the count advances.
struct LeftPack {
  uint64_t lanes[256];  // byte l: the l-th selected lane of the mask
  LeftPack() {
    for (int m = 0; m < 256; ++m) {
      uint64_t v = 0;
      int n = 0;
      for (int l = 0; l < 8; ++l)
        if (m >> l & 1) v |= static_cast<uint64_t>(l) << (8 * n++);
      lanes[m] = v;
    }
  }
};
const LeftPack kLeftPack;

template <>
inline int64_t pack_nearer<float>(const float* dist, int64_t from, int64_t to, float bound, int32_t* near) {
  int64_t n = 0;
  int64_t j = from;
  const __m256 b = _mm256_set1_ps(bound);
  const __m256i step = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  for (; j + 8 <= to; j += 8) {
    const int mask = _mm256_movemask_ps(_mm256_cmp_ps(_mm256_loadu_ps(dist + j), b, _CMP_LT_OQ));
    const __m256i perm = _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(static_cast<int64_t>(kLeftPack.lanes[mask])));
    const __m256i index = _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(j)), step);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(near + n), _mm256_permutevar8x32_epi32(index, perm));
    n += __builtin_popcount(mask);
  }
  return n + pack_nearer_scalar(dist, j, to, bound, near + n);
}
#endif

// No fused multiply-add in the distances: d = (dx*dx + dy*dy) + dz*dz rounded after every operation is what
// plain tensor ops compute (torch's kernels, an exported ONNX graph), so every implementation finds the same
// neighbours, ties included. The aggregation below keeps -march=native's FMAs.
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")
// The K nearest points so far, nearest first, as a bounded insertion sort: a strictly smaller distance enters,
// so among equal distances the point seen first stays.
template <typename T>
struct SortedList {
  int64_t K;
  std::vector<T> d;
  std::vector<int64_t> index;
  explicit SortedList(int64_t k) : K(k), d(k), index(k) {}
  void reset() {
    std::fill(d.begin(), d.end(), std::numeric_limits<T>::infinity());
    std::fill(index.begin(), index.end(), int64_t(-1));
  }
  T bound() const { return d[K - 1]; }
  void insert(T v, int64_t j) {
    if (!(v < d[K - 1])) return;
    int64_t p = K - 1;
    while (p > 0 && v < d[p - 1]) {
      d[p] = d[p - 1];
      index[p] = index[p - 1];
      --p;
    }
    d[p] = v;
    index[p] = j;
  }
  void write(int64_t* out) const { std::memcpy(out, index.data(), K * sizeof(int64_t)); }
};

#if defined(__AVX2__)
// The same list for float distances and K <= 16, in two registers of distances and two of indices (an index
// travels as the bits of a float lane): an insertion compares all 16 entries with the new distance at once,
// and every entry greater takes its left neighbour, or the new one if it is the first greater. No branch at
// all (the scalar list's mispredictions were most of its time): a distance not below the K-th changes only
// entries past K, the list's overflow, which is never written out and stays sorted and not below the K-th,
// so the masks stay a suffix; NaN and infinity change nothing.
struct SortedList16 {
  int64_t K;
  __m256i kth_lane;
  __m256 d0, d1, i0, i1;
  explicit SortedList16(int64_t k) : K(k), kth_lane(_mm256_set1_epi32(static_cast<int>((k - 1) % 8))) {}
  void reset() {
    d0 = d1 = _mm256_set1_ps(std::numeric_limits<float>::infinity());
    i0 = i1 = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
  }
  float bound() const { return _mm256_cvtss_f32(_mm256_permutevar8x32_ps(K <= 8 ? d0 : d1, kth_lane)); }
  // Lane l of the pair (a0, a1) moved to lane l + 1; lane 0 of the first register takes `first`.
  static void shift_right(__m256 a0, __m256 a1, __m256 first, __m256& s0, __m256& s1) {
    const __m256i right = _mm256_setr_epi32(0, 0, 1, 2, 3, 4, 5, 6);
    s0 = _mm256_blend_ps(_mm256_permutevar8x32_ps(a0, right), first, 1);
    s1 = _mm256_blend_ps(_mm256_permutevar8x32_ps(a1, right), _mm256_permutevar8x32_ps(a0, _mm256_set1_epi32(7)), 1);
  }
  void insert(float v, int64_t j) {
    const __m256 dv = _mm256_set1_ps(v);
    const __m256 jv = _mm256_castsi256_ps(_mm256_set1_epi32(static_cast<int32_t>(j)));
    const __m256 g0 = _mm256_cmp_ps(d0, dv, _CMP_GT_OQ), g1 = _mm256_cmp_ps(d1, dv, _CMP_GT_OQ);
    __m256 p0, p1, s0, s1, t0, t1;
    shift_right(g0, g1, _mm256_setzero_ps(), p0, p1);  // whether the entry to the left is greater too
    shift_right(d0, d1, dv, s0, s1);
    shift_right(i0, i1, jv, t0, t1);
    d0 = _mm256_blendv_ps(d0, _mm256_blendv_ps(dv, s0, p0), g0);
    d1 = _mm256_blendv_ps(d1, _mm256_blendv_ps(dv, s1, p1), g1);
    i0 = _mm256_blendv_ps(i0, _mm256_blendv_ps(jv, t0, p0), g0);
    i1 = _mm256_blendv_ps(i1, _mm256_blendv_ps(jv, t1, p1), g1);
  }
  void write(int64_t* out) const {
    int32_t index[16];
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(index), _mm256_castps_si256(i0));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(index + 8), _mm256_castps_si256(i1));
    for (int64_t k = 0; k < K; ++k) out[k] = index[k];
  }
};
#endif

// Squared distances from explicit differences (not |a|^2 + |b|^2 - 2ab): the same pair always gets the
// same bits whichever level or batch it is computed in, so neighbour sets are reproducible.
// The result is that of the insertion sort over the distances in index order, computed in three passes:
// every distance, W at a time, from the reference points laid out by coordinate (x..., y..., z... per
// sample); the sort over the first `seed` points, whose K-th distance bounds the final K-th; the sort over
// the rest of the points nearer than that bound alone (a farther one would be refused anyway), picked
// without a branch. One distance at a time, the refusals' mispredicted branches were most of the time.
template <typename T, typename List>
void knn_rows(const T* query, const T* ref, int64_t B, int64_t Nq, int64_t Nr, int64_t K, int exclude_self,
              int64_t* out, int threads) {
  using V = typename Simd<T>::V;
  constexpr int W = Simd<T>::W;
  std::vector<T> soa(static_cast<size_t>(B * Nr * 3));
  for (int64_t b = 0; b < B; ++b)
    for (int64_t j = 0; j < Nr; ++j)
      for (int a = 0; a < 3; ++a) soa[(b * 3 + a) * Nr + j] = ref[(b * Nr + j) * 3 + a];
  const T inf = std::numeric_limits<T>::infinity();
  const int64_t seed = std::min(Nr, std::max<int64_t>(4 * K, Nr / 8));  // measured: N/4 to N/16 alike
#pragma omp parallel num_threads(threads)
  {
    std::vector<T> dist(Nr);
    std::vector<int32_t> near(Nr + 8);  // room for a whole vector of indices past the last one kept
    List best(K);
#pragma omp for schedule(static)
    for (int64_t r = 0; r < B * Nq; ++r) {
      const int64_t b = r / Nq, i = r % Nq;
      const T qx = query[r * 3], qy = query[r * 3 + 1], qz = query[r * 3 + 2];
      const T* rx = soa.data() + b * 3 * Nr;
      const T* ry = rx + Nr;
      const T* rz = ry + Nr;
      int64_t j = 0;
      for (; j + W <= Nr; j += W) {
        const V dx = load<V>(rx + j) - qx, dy = load<V>(ry + j) - qy, dz = load<V>(rz + j) - qz;
        store(dist.data() + j, dx * dx + dy * dy + dz * dz);
      }
      for (; j < Nr; ++j) {
        const T dx = rx[j] - qx, dy = ry[j] - qy, dz = rz[j] - qz;
        dist[j] = dx * dx + dy * dy + dz * dz;
      }
      if (exclude_self) dist[i] = inf;  // never its own neighbour: refused like any infinite distance
      best.reset();
      for (j = 0; j < seed; ++j) best.insert(dist[j], j);
      const int64_t n = pack_nearer(dist.data(), seed, Nr, best.bound(), near.data());
      for (int64_t c = 0; c < n; ++c) best.insert(dist[near[c]], near[c]);
      best.write(out + r * K);
    }
  }
}

template <typename T>
void knn_impl(const T* query, const T* ref, int64_t B, int64_t Nq, int64_t Nr, int64_t K, int exclude_self,
              int64_t* out, int threads) {
#if defined(__AVX2__)
  if constexpr (std::is_same_v<T, float>) {
    if (K <= 16) return knn_rows<T, SortedList16>(query, ref, B, Nq, Nr, K, exclude_self, out, threads);
  }
#endif
  knn_rows<T, SortedList<T>>(query, ref, B, Nq, Nr, K, exclude_self, out, threads);
}

#pragma GCC pop_options

// The cosine of a neighbour direction with support sc, one expression for every kernel (and lane width): the
// backward recomputes it and must find the same bits, so its relu masks are the forward's.
template <typename X, typename U>
inline X support_cosine(X dx, X dy, X dz, U u0, U u1, U u2) {
  return dx * u0 + dy * u1 + dz * u2;
}

// One neighbour's candidates for every (s, c) of [sc0, sc1): v = relu(d . u_sc) * f_sc (f = 1 without
// features), kept where larger than the running best. Separate instantiations keep the inner loop branch-free.
template <typename T, bool HasFeat, bool First, bool Argmax>
inline void update_best(T dx, T dy, T dz, const T* u0, const T* u1, const T* u2, const T* f, int64_t sc0,
                        int64_t sc1, uint8_t j, T* best, uint8_t* arg) {
  for (int64_t sc = sc0; sc < sc1; ++sc) {
    T t = support_cosine(dx, dy, dz, u0[sc], u1[sc], u2[sc]);
    t = t > T(0) ? t : T(0);
    const T v = HasFeat ? t * f[sc] : t;
    if (First) {
      best[sc] = v;
      if (Argmax) arg[sc] = 0;
    } else {
      const bool up = v > best[sc];
      best[sc] = up ? v : best[sc];
      if (Argmax) arg[sc] = up ? j : arg[sc];
    }
  }
}

// The running maximum of R vectors of supports [sc0, sc0 + R*W) over all K neighbours, kept in registers
// (the arg-max as integer lanes, narrowed to uint8 once at the end): the same comparisons as update_best.
template <typename T, int R, bool HasFeat, bool Argmax>
inline void best_block(const T* d, const int64_t* nb, const T* u0, const T* u1, const T* u2, const T* feat,
                       int64_t row0, int64_t feat_stride, int64_t K, int64_t sc0, T* best, uint8_t* arg) {
  using V = typename Simd<T>::V;
  using I = typename Simd<T>::I;
  constexpr int W = Simd<T>::W;
  V ua[R], ub[R], uc[R], bv[R] = {};
  I av[R] = {};
#pragma GCC unroll 4
  for (int q = 0; q < R; ++q) {
    ua[q] = load<V>(u0 + sc0 + q * W);
    ub[q] = load<V>(u1 + sc0 + q * W);
    uc[q] = load<V>(u2 + sc0 + q * W);
  }
  // K >= 1: neighbour 0 starts the maximum, the others replace it where strictly larger.
  for (int64_t j = 0; j < K; ++j) {
    const V dx = V{} + d[j * 3], dy = V{} + d[j * 3 + 1], dz = V{} + d[j * 3 + 2];
    const T* f = HasFeat ? feat + (row0 + nb[j]) * feat_stride + sc0 : nullptr;
    const I jv = I{} + static_cast<typename Simd<T>::L>(j);
#pragma GCC unroll 4
    for (int q = 0; q < R; ++q) {
      V t = support_cosine(dx, dy, dz, ua[q], ub[q], uc[q]);
      t = t > V{} ? t : V{};
      const V v = HasFeat ? t * load<V>(f + q * W) : t;
      const I up = j == 0 ? ~I{} : (v > bv[q]);
      bv[q] = up ? v : bv[q];
      if (Argmax) av[q] = up ? jv : av[q];
    }
  }
#pragma GCC unroll 4
  for (int q = 0; q < R; ++q) {
    store(best + sc0 + q * W, bv[q]);
    if (Argmax) store(arg + sc0 + q * W, __builtin_convertvector(av[q], typename Simd<T>::U8));
  }
}

// feat == nullptr: surface convolution (f = 1). Otherwise feat points at the first support channel of
// row 0 and rows are feat_stride apart; centre (may be nullptr) likewise with the same stride.
// argmax == nullptr: inference, no arg-max kept (only the backward reads it).
template <typename T, bool HasFeat, bool Argmax>
void aggregate_forward_rows(const T* dirs, const int64_t* nbr, const T* sup, const T* feat, const T* centre,
                            int64_t feat_stride, int64_t B, int64_t N, int64_t K, int64_t S, int64_t C,
                            T* out, uint8_t* argmax, int threads) {
  constexpr int W = Simd<T>::W;
  constexpr int R = 2;
  const int64_t SC = S * C;
  const T* u0 = sup;
  const T* u1 = sup + SC;
  const T* u2 = sup + 2 * SC;
#pragma omp parallel num_threads(threads)
  {
    std::vector<T> best(SC);
#pragma omp for schedule(static)
    for (int64_t r = 0; r < B * N; ++r) {
      const int64_t row0 = (r / N) * N;
      const T* d = dirs + r * K * 3;
      const int64_t* nb = nbr + r * K;
      uint8_t* arg = Argmax ? argmax + r * SC : nullptr;
      int64_t sc = 0;
      for (; sc + R * W <= SC; sc += R * W)
        best_block<T, R, HasFeat, Argmax>(d, nb, u0, u1, u2, feat, row0, feat_stride, K, sc, best.data(), arg);
      for (; sc + W <= SC; sc += W)
        best_block<T, 1, HasFeat, Argmax>(d, nb, u0, u1, u2, feat, row0, feat_stride, K, sc, best.data(), arg);
      for (int64_t j = 0; j < K && sc < SC; ++j) {  // the last SC % W supports, one at a time
        const T* f = HasFeat ? feat + (row0 + nb[j]) * feat_stride : nullptr;
        const uint8_t jj = static_cast<uint8_t>(j);
        if (j == 0)
          update_best<T, HasFeat, true, Argmax>(d[0], d[1], d[2], u0, u1, u2, f, sc, SC, jj, best.data(), arg);
        else
          update_best<T, HasFeat, false, Argmax>(d[j * 3], d[j * 3 + 1], d[j * 3 + 2], u0, u1, u2, f, sc, SC, jj,
                                                 best.data(), arg);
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

template <typename T>
void aggregate_forward_impl(const T* dirs, const int64_t* nbr, const T* sup, const T* feat, const T* centre,
                            int64_t feat_stride, int64_t B, int64_t N, int64_t K, int64_t S, int64_t C,
                            T* out, uint8_t* argmax, int threads) {
  auto run = feat ? (argmax ? aggregate_forward_rows<T, true, true> : aggregate_forward_rows<T, true, false>)
                  : (argmax ? aggregate_forward_rows<T, false, true> : aggregate_forward_rows<T, false, false>);
  run(dirs, nbr, sup, feat, centre, feat_stride, B, N, K, S, C, out, argmax, threads);
}

// The backward of one sample over supports [sc0, sc0 + R*W), every point in turn: each neighbour j contributes
// to the lanes whose arg-max it is (and whose relu is active), the other lanes add exact zeros, so every sum
// is the one a loop over the arg-max neighbours alone makes, in the same order (points ascending). A tile of
// supports keeps the sample's feature columns it reads and writes in cache and its support gradient in
// registers.
template <typename T, int R, bool HasFeat, bool GradFeat>
inline void backward_tile(const T* dirs, const int64_t* nbr, const T* u0, const T* u1, const T* u2, const T* feat,
                          int64_t feat_stride, int64_t b, int64_t N, int64_t K, int64_t SC, int64_t C,
                          const T* grad_out, const uint8_t* argmax, T* grad_feat, T* gs, int64_t sc0,
                          T* ftile, T* gtile) {
  using V = typename Simd<T>::V;
  using I = typename Simd<T>::I;
  using L = typename Simd<T>::L;
  constexpr int W = Simd<T>::W;
  constexpr int RW = R * W;
  // The tile's columns of the sample's features and of their gradient, packed (N, R*W): rows of the linear
  // output are often a power of two apart, and a column of them would share a handful of cache sets.
  if (HasFeat)
    for (int64_t n = 0; n < N; ++n) std::memcpy(ftile + n * RW, feat + (b * N + n) * feat_stride + sc0, RW * sizeof(T));
  if (GradFeat) std::memset(gtile, 0, N * RW * sizeof(T));
  // The output channel c of every lane's support s * C + c: contiguous unless the tile wraps past C.
  const int64_t c0 = sc0 % C;
  const bool contiguous = c0 + RW <= C;
  int64_t channel[RW];
  for (int l = 0; l < RW; ++l) channel[l] = (sc0 + l) % C;
  V ua[R], ub[R], uc[R], sx[R], sy[R], sz[R];
#pragma GCC unroll 4
  for (int q = 0; q < R; ++q) {
    ua[q] = load<V>(u0 + sc0 + q * W);
    ub[q] = load<V>(u1 + sc0 + q * W);
    uc[q] = load<V>(u2 + sc0 + q * W);
    sx[q] = load<V>(gs + sc0 + q * W);
    sy[q] = load<V>(gs + SC + sc0 + q * W);
    sz[q] = load<V>(gs + 2 * SC + sc0 + q * W);
  }
  for (int64_t i = 0; i < N; ++i) {
    const int64_t r = b * N + i;
    const T* d = dirs + r * K * 3;
    const int64_t* nb = nbr + r * K;
    const uint8_t* a = argmax + r * SC + sc0;
    const T* g = grad_out + r * C;
    T g_lanes[RW];
    if (!contiguous)
      for (int l = 0; l < RW; ++l) g_lanes[l] = g[channel[l]];
    const T* g_tile = contiguous ? g + c0 : g_lanes;
    V gv[R];
    I av[R];
#pragma GCC unroll 4
    for (int q = 0; q < R; ++q) {
      gv[q] = load<V>(g_tile + q * W);
      av[q] = __builtin_convertvector(load<typename Simd<T>::U8>(a + q * W), I);
    }
    for (int64_t j = 0; j < K; ++j) {
      const V dx = V{} + d[j * 3], dy = V{} + d[j * 3 + 1], dz = V{} + d[j * 3 + 2];
      const int64_t row = nb[j] * RW;
      const I jv = I{} + static_cast<L>(j);
#pragma GCC unroll 4
      for (int q = 0; q < R; ++q) {
        const V t = support_cosine(dx, dy, dz, ua[q], ub[q], uc[q]);
        const V gm = ((av[q] == jv) & (t > V{})) ? gv[q] : V{};  // g where j is the active arg-max, else 0
        V w = gm;
        if (HasFeat) w = gm * load<V>(ftile + row + q * W);
        if (GradFeat) {
          T* gf = gtile + row + q * W;
          store(gf, load<V>(gf) + gm * t);
        }
        sx[q] += w * dx;
        sy[q] += w * dy;
        sz[q] += w * dz;
      }
    }
  }
#pragma GCC unroll 4
  for (int q = 0; q < R; ++q) {
    store(gs + sc0 + q * W, sx[q]);
    store(gs + SC + sc0 + q * W, sy[q]);
    store(gs + 2 * SC + sc0 + q * W, sz[q]);
  }
  if (GradFeat)
    for (int64_t n = 0; n < N; ++n)
      std::memcpy(grad_feat + (b * N + n) * feat_stride + sc0, gtile + n * RW, RW * sizeof(T));
}

// The last SC % W supports of one sample, one at a time, in the same order.
template <typename T>
void backward_tail(const T* dirs, const int64_t* nbr, const T* u0, const T* u1, const T* u2, const T* feat,
                   int64_t feat_stride, int64_t b, int64_t N, int64_t K, int64_t SC, int64_t C, const T* grad_out,
                   const uint8_t* argmax, T* grad_feat, T* gs, int64_t sc0) {
  for (int64_t i = 0; i < N; ++i) {
    const int64_t r = b * N + i;
    const T* d = dirs + r * K * 3;
    const int64_t* nb = nbr + r * K;
    for (int64_t sc = sc0; sc < SC; ++sc) {
      const int64_t j = argmax[r * SC + sc];
      const T dx = d[j * 3], dy = d[j * 3 + 1], dz = d[j * 3 + 2];
      const T t = support_cosine(dx, dy, dz, u0[sc], u1[sc], u2[sc]);
      if (!(t > T(0))) continue;  // relu inactive: no gradient to the feature or the support
      const T gg = grad_out[r * C + sc % C];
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
  constexpr int W = Simd<T>::W;
  constexpr int R = 2;
  const int64_t SC = S * C;
  const T* u0 = sup;
  const T* u1 = sup + SC;
  const T* u2 = sup + 2 * SC;
  const int nt = threads < 1 ? 1 : threads;
  auto tile = feat ? (grad_feat ? backward_tile<T, R, true, true> : backward_tile<T, R, true, false>)
                   : backward_tile<T, R, false, false>;
  auto tile1 = feat ? (grad_feat ? backward_tile<T, 1, true, true> : backward_tile<T, 1, true, false>)
                    : backward_tile<T, 1, false, false>;
  std::vector<T> partial(static_cast<size_t>(nt) * 3 * SC, T(0));
#pragma omp parallel num_threads(nt)
  {
    T* gs = partial.data() + static_cast<size_t>(omp_get_thread_num()) * 3 * SC;
    std::vector<T> ftile(feat ? N * R * W : 0), gtile(grad_feat ? N * R * W : 0);
    const int64_t tail = SC - SC % W;  // tiles write their columns whole; the tail accumulates into zeros
#pragma omp for schedule(static)
    for (int64_t b = 0; b < B; ++b) {
      if (grad_feat) {
        for (int64_t i = 0; i < N; ++i)
          std::memset(grad_feat + (b * N + i) * feat_stride + tail, 0, (SC - tail) * sizeof(T));
      }
      if (grad_centre) {
        for (int64_t i = 0; i < N; ++i)
          std::memcpy(grad_centre + (b * N + i) * feat_stride, grad_out + (b * N + i) * C, C * sizeof(T));
      }
      int64_t sc = 0;
      for (; sc + R * W <= SC; sc += R * W)
        tile(dirs, nbr, u0, u1, u2, feat, feat_stride, b, N, K, SC, C, grad_out, argmax, grad_feat, gs, sc,
             ftile.data(), gtile.data());
      for (; sc + W <= SC; sc += W)
        tile1(dirs, nbr, u0, u1, u2, feat, feat_stride, b, N, K, SC, C, grad_out, argmax, grad_feat, gs, sc,
              ftile.data(), gtile.data());
      backward_tail(dirs, nbr, u0, u1, u2, feat, feat_stride, b, N, K, SC, C, grad_out, argmax, grad_feat, gs, sc);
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
