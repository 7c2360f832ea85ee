// FADNet's narrow layers, vectorised over the image width: convolutions (stride 1 or 2) with few output
// channels (fadnet_thin_conv), the decoders' 4x4 stride-2 transposed convolution (fadnet_thin_deconv) and
// RB-NetS's warped right view with its photometric error (fadnet_warp_error).
//
// oneDNN vectorises a convolution over its output channels (16 fp32 lanes with AVX-512), so a
// layer with 1 or 8 outputs at full resolution leaves most of every vector empty. Here each
// vector holds neighbouring output pixels (16 or 8, see LANES) of one output channel instead: the
// input rows the kernel window needs are copied once into a planar, zero-padded ring of rows (one per thread),
// and every (row, column, input channel) tap is one unaligned load and one multiply-add per
// output channel. The input may be several tensors read as if concatenated along the channels
// (the decoder's cat(upconv, upflow, skip) is never written out), each with any strides.
//
// Built at run time by fadnet_nas.deploy.kernels with the host's C++ compiler (-O3 -march=native
// -fopenmp, the flags Inductor's own CPU kernels use); vectors are GCC vector extensions, so the
// compiler picks the instruction set. Threads: OpenMP, the libgomp torch has already loaded.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <omp.h>

namespace {

// A vector is one register of the widest float SIMD the compiler targets: 16 lanes with AVX-512, else 8
// (AVX2; elsewhere the compiler splits or emulates it). The register blocks below are sized per width:
// AVX-512 has 32 vector registers, AVX2 16. AVX-512's blocks built for AVX2 (16-lane vectors, each two
// registers) spilled their accumulators to the stack and ran 2-18x slower than oneDNN (benchmarks/README.md).
#if defined(__AVX512F__)
#define FADNET_LANES 16
#else
#define FADNET_LANES 8
#endif
typedef float vf __attribute__((vector_size(4 * FADNET_LANES)));
typedef float vfu __attribute__((vector_size(4 * FADNET_LANES), aligned(4)));
typedef int vi __attribute__((vector_size(4 * FADNET_LANES)));

inline vf load(const float* p) { return *(const vfu*)p; }
inline vf splat(float s) { return vf{} + s; }
// act: 0 none, 1 relu, 2 leaky relu with `slope`
inline vf activate(vf a, int act, float slope) {
  if (act == 1) return a > 0 ? a : vf{};
  if (act == 2) return a > 0 ? a : a * slope;
  return a;
}

struct Piece {           // element (b, c, y, x) is data[b*sb + c*sc + y*sy + x*sx]
  const float* data;
  int64_t sb, sc, sy, sx;
  int32_t channels;
};

constexpr int LANES = FADNET_LANES;
// Shuffle indices into the concatenation (a, b) of two vectors: the even and the odd elements (a stride-2 row
// split into its column phases), and a's and b's elements interleaved, first and second half (the phases joined).
#if FADNET_LANES == 16
const vi EVENS = {0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30};
const vi ODDS = {1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31};
const vi INTERLEAVE_LO = {0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23};
const vi INTERLEAVE_HI = {8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31};
#else
const vi EVENS = {0, 2, 4, 6, 8, 10, 12, 14};
const vi ODDS = {1, 3, 5, 7, 9, 11, 13, 15};
const vi INTERLEAVE_LO = {0, 8, 1, 9, 2, 10, 3, 11};
const vi INTERLEAVE_HI = {4, 12, 5, 13, 6, 14, 7, 15};
#endif
constexpr int BIG = 8;  // output channels per block (cout > 8 is split into blocks of 8 and a remainder)

// Where the taps of one output row are: rows[dy] is the ring row of input row s*y + dy - pad;
// within it, channel ci starts at ci * cs and tap dx of output column x is at x + col[dx].
// Stride 1 keeps each channel as one zero-padded row (col[dx] = dx); stride 2 keeps its even and
// odd padded columns as two half rows, so that LANES neighbouring outputs still read LANES neighbouring floats.
struct Taps {
  const float* rows[16];
  int64_t col[16];
  int64_t cs;
  int k, cin;
};

// One block of COB output channels over XT vectors of LANES pixels starting at output column x0. `w`
// is the block's packed weight: for every tap (dy, dx, ci) its COB output channels side by side.
template <int COB, int XT>
void block(const Taps& t, int x0, const float* w, const float* bias, int act, float slope, int64_t osc, int64_t osx,
           float* orow, int width) {
  vf acc[XT][COB];
  for (int co = 0; co < COB; ++co)
    for (int u = 0; u < XT; ++u) acc[u][co] = splat(bias ? bias[co] : 0.f);
  for (int dy = 0; dy < t.k; ++dy)
    for (int dx = 0; dx < t.k; ++dx) {
      const float* src = t.rows[dy] + t.col[dx] + x0;
      for (int ci = 0; ci < t.cin; ++ci, w += COB, src += t.cs) {
        vf v[XT];
        for (int u = 0; u < XT; ++u) v[u] = load(src + LANES * u);
        for (int co = 0; co < COB; ++co) {
          const float s = w[co];
          for (int u = 0; u < XT; ++u) acc[u][co] += v[u] * s;
        }
      }
    }
  for (int u = 0; u < XT; ++u) {
    const int base = x0 + LANES * u;
    const int n = std::min(LANES, width - base);
    if (n <= 0) break;
    for (int co = 0; co < COB; ++co) {
      const vf a = activate(acc[u][co], act, slope);
      float* o = orow + co * osc + (int64_t)base * osx;
      if (osx == 1 && n == LANES) *(vfu*)o = a;
      else
        for (int l = 0; l < n; ++l) o[l * osx] = a[l];
    }
  }
}

// A one-output stride-1 layer, two output rows (y and y + 1) at once: input row j of the k + 1 in t.rows
// serves tap row j of the first and tap row j - 1 of the second, so each load feeds two multiply-adds.
// `w` is (k, k, cin).
template <int XT>
void pair_block(const Taps& t, int x0, const float* w, float bias, int act, float slope, float* o0, float* o1, int width) {
  vf a0[XT], a1[XT];
  for (int u = 0; u < XT; ++u) a0[u] = splat(bias), a1[u] = splat(bias);
  const int k = t.k, cin = t.cin;
  for (int j = 0; j <= k; ++j)
    for (int dx = 0; dx < k; ++dx) {
      const float* src = t.rows[j] + t.col[dx] + x0;
      const float* w0 = w + (int64_t)(j * k + dx) * cin;        // tap row j of output row y (j < k)
      const float* w1 = w + (int64_t)((j - 1) * k + dx) * cin;  // tap row j - 1 of output row y + 1 (j >= 1)
      if (j == 0) {
        for (int ci = 0; ci < cin; ++ci, src += t.cs)
          for (int u = 0; u < XT; ++u) a0[u] += load(src + LANES * u) * w0[ci];
      } else if (j == k) {
        for (int ci = 0; ci < cin; ++ci, src += t.cs)
          for (int u = 0; u < XT; ++u) a1[u] += load(src + LANES * u) * w1[ci];
      } else {
        for (int ci = 0; ci < cin; ++ci, src += t.cs) {
          const float s0 = w0[ci], s1 = w1[ci];
          for (int u = 0; u < XT; ++u) {
            const vf v = load(src + LANES * u);
            a0[u] += v * s0;
            a1[u] += v * s1;
          }
        }
      }
    }
  for (int u = 0; u < XT; ++u) {
    const int base = x0 + LANES * u, n = std::min(LANES, width - base);
    if (n <= 0) break;
    const vf r0 = activate(a0[u], act, slope), r1 = activate(a1[u], act, slope);
    if (n == LANES) *(vfu*)(o0 + base) = r0, *(vfu*)(o1 + base) = r1;
    else
      for (int l = 0; l < n; ++l) o0[base + l] = r0[l], o1[base + l] = r1[l];
  }
}

// Output-channel blocks: BIG channels each and the remainder.
struct Blocking {
  int co[16], size[16], count;
};

Blocking blocking(int cout) {
  Blocking b{};
  int co = 0;
  for (; co + BIG <= cout; co += BIG) b.co[b.count] = co, b.size[b.count++] = BIG;
  if (co < cout) b.co[b.count] = co, b.size[b.count++] = cout - co;
  return b;
}

// The whole output row: column chunk after column chunk, and in each every block (more pixels per block
// the fewer channels it has), so that the input columns a chunk reads stay in L1 across its blocks.
// `packed` holds each block's weights one after another.
constexpr int CHUNK = LANES * 12;  // a multiple of every block's width below

void row_all(const Taps& t, const float* packed, const float* bias, int act, float slope, int cout, int64_t osc, int64_t osx,
             float* orow, int width) {
  const Blocking bl = blocking(cout);
  for (int c0 = 0; c0 < width; c0 += CHUNK) {
    const int c1 = std::min(width, c0 + CHUNK);
    for (int i = 0; i < bl.count; ++i) {
      const int co = bl.co[i];
      const float* w = packed + (int64_t)co * t.k * t.k * t.cin;
      const float* bb = bias ? bias + co : nullptr;
      float* o = orow + co * osc;
#define FADNET_BLOCK(C, X) \
  case C: for (int x0 = c0; x0 < c1; x0 += LANES * X) block<C, X>(t, x0, w, bb, act, slope, osc, osx, o, width); break;
      switch (bl.size[i]) {
#if FADNET_LANES == 16  // COB x XT accumulators: at most 24 of the 32 registers
        FADNET_BLOCK(1, 6) FADNET_BLOCK(2, 6) FADNET_BLOCK(3, 6) FADNET_BLOCK(4, 4) FADNET_BLOCK(5, 4) FADNET_BLOCK(6, 3)
        FADNET_BLOCK(7, 3) FADNET_BLOCK(8, 3)
#else  // at most 12 of the 16, the XT loads beside them
        FADNET_BLOCK(1, 6) FADNET_BLOCK(2, 4) FADNET_BLOCK(3, 3) FADNET_BLOCK(4, 2) FADNET_BLOCK(5, 2) FADNET_BLOCK(6, 2)
        FADNET_BLOCK(7, 1) FADNET_BLOCK(8, 1)
#endif
        default: break;
      }
#undef FADNET_BLOCK
    }
  }
}

// Copies input row y of image b (all pieces, channel after channel, `cs` floats apart) into `dst`, at
// columns [pad, pad + width); with stride 2 the padded row's even columns, then (at `half`) its odd ones.
// Only the image's columns are written: the ring is zeroed once (new_ring), so padding and slack stay 0.
void fill_row(const Piece* pieces, int npieces, int b, int y, int height, int width, int pad, int stride, int64_t cs,
              int64_t half, float* dst, int cin) {
  if (y < 0 || y >= height) {
    for (int c = 0; c < cin; ++c) {
      float* d = dst + (int64_t)c * cs;
      if (stride == 1) std::memset(d + pad, 0, sizeof(float) * width);
      else std::memset(d, 0, sizeof(float) * cs);
    }
    return;
  }
  int c0 = 0;
  for (int i = 0; i < npieces; ++i) {
    const Piece& p = pieces[i];
    const float* src = p.data + b * p.sb + y * p.sy;
    for (int c = 0; c < p.channels; ++c) {  // per channel: the compiler gathers the interleaved case
      const float* sc = src + c * p.sc;
      float* d = dst + (int64_t)(c0 + c) * cs;
      if (stride == 1) {
        if (p.sx == 1) std::memcpy(d + pad, sc, sizeof(float) * width);
        else
          for (int x = 0; x < width; ++x) d[pad + x] = sc[x * p.sx];
        continue;
      }
      int x = 0;
      if (p.sx == 1) {  // a planar row: split 32 columns at a time into their even and odd halves
        // padded column j = x + pad: its parity is that of x + pad
        float* first = d + (pad & 1) * half + (pad >> 1);        // where column x = 0 goes
        float* second = d + ((pad + 1) & 1) * half + ((pad + 1) >> 1);  // where column x = 1 goes
        for (; x + 2 * LANES <= width; x += 2 * LANES) {
          const vf a = load(sc + x), bb = load(sc + x + LANES);
          *(vfu*)(first + x / 2) = __builtin_shuffle(a, bb, EVENS);
          *(vfu*)(second + x / 2) = __builtin_shuffle(a, bb, ODDS);
        }
      }
      for (; x < width; ++x) {
        const int j = x + pad;
        d[(j & 1) * half + (j >> 1)] = sc[x * p.sx];
      }
    }
    c0 += p.channels;
  }
}

// A ring of `slots` rows of `cin` channels `cs` floats apart, zeroed.
float* new_ring(int slots, int cin, int64_t cs) {
  const size_t n = (size_t)slots * cin * cs;
  float* ring = new float[n];
  std::memset(ring, 0, sizeof(float) * n);
  return ring;
}

// ConvTranspose2d(k=4, stride 2, padding 1), one output row of parity py: output column 2i + px reads input
// columns i (kx 1) and i - 1 (kx 3) for px = 0, i + 1 (kx 0) and i (kx 2) for px = 1, from the two input
// rows rows[0], rows[1]; `w` holds, per (row, ci), the four (kx) weights of each of the COB outputs.
// Writes COB planar output rows (channel stride osc), the two column phases interleaved.
template <int COB, int XT>
void deconv_block(const float* const* rows, int cin, int64_t cs, int i0, const float* w, int act, float slope,
                  int64_t osc, float* orow, int owidth) {
  vf even[XT][COB], odd[XT][COB];
  for (int co = 0; co < COB; ++co)
    for (int u = 0; u < XT; ++u) even[u][co] = vf{}, odd[u][co] = vf{};
  for (int r = 0; r < 2; ++r) {
    const float* src = rows[r] + 1 + i0;  // the ring rows are padded by one column
    for (int ci = 0; ci < cin; ++ci, src += cs, w += 4 * COB) {
      vf left[XT], mid[XT], right[XT];
      for (int u = 0; u < XT; ++u)
        left[u] = load(src + LANES * u - 1), mid[u] = load(src + LANES * u), right[u] = load(src + LANES * u + 1);
      for (int co = 0; co < COB; ++co) {
        const float w0 = w[co], w1 = w[COB + co], w2 = w[2 * COB + co], w3 = w[3 * COB + co];
        for (int u = 0; u < XT; ++u) {
          even[u][co] += mid[u] * w0;  // one multiply-add each (a + b*c + d*e would be a multiply, an fma and an add)
          even[u][co] += left[u] * w1;
          odd[u][co] += right[u] * w2;
          odd[u][co] += mid[u] * w3;
        }
      }
    }
  }
  for (int u = 0; u < XT; ++u) {
    const int base = 2 * (i0 + LANES * u), n = std::min(2 * LANES, owidth - base);
    if (n <= 0) break;
    for (int co = 0; co < COB; ++co) {
      const vf a = activate(__builtin_shuffle(even[u][co], odd[u][co], INTERLEAVE_LO), act, slope);
      const vf b = activate(__builtin_shuffle(even[u][co], odd[u][co], INTERLEAVE_HI), act, slope);
      float* o = orow + co * osc + base;
      if (n == 2 * LANES) *(vfu*)o = a, *(vfu*)(o + LANES) = b;
      else
        for (int l = 0; l < n; ++l) o[l] = l < LANES ? a[l] : b[l - LANES];
    }
  }
}

// Output-channel blocks of the transposed convolution: 4 channels each and the remainder.
Blocking deconv_blocking(int cout) {
  Blocking b{};
  int co = 0;
  for (; co + 4 <= cout && b.count < 15; co += 4) b.co[b.count] = co, b.size[b.count++] = 4;
  if (co < cout) b.co[b.count] = co, b.size[b.count++] = cout - co;
  return b;
}

}  // namespace

extern "C" {

// ConvTranspose2d(cin, cout, 4, stride 2, padding 1, no bias) then an activation (0 none, 1 relu, 2 leaky),
// FADNet's upconv and upflow layers: (B, cin, H, W) pieces -> a contiguous (B, cout, 2H, 2W) `out`.
// weight: the layer's own (cin, cout, 4, 4), contiguous. Returns 0, or 1 for arguments it does not take.
int fadnet_thin_deconv(const Piece* pieces, int npieces, int batch, int height, int width, const float* weight, int cout,
                       int act, float slope, float* out, int nthreads) {
  if (cout < 1 || cout > 64 || npieces < 1) return 1;
  int cin = 0;
  for (int i = 0; i < npieces; ++i) cin += pieces[i].channels;
  const int oh = 2 * height, ow = 2 * width;
  const int64_t slack = 2 * LANES, cs = width + 2 + slack, osc = (int64_t)oh * ow;
  // packed[py][block][r][ci][kx choice][co] (blocks of deconv_blocking): kx choices 1, 3 (even columns), 0, 2 (odd); input row r = 0 is the
  // upper one: for py = 0 rows y/2 - 1 (ky 3) and y/2 (ky 1), for py = 1 rows (y-1)/2 (ky 2) and (y+1)/2 (ky 0)
  const Blocking bl = deconv_blocking(cout);
  const int ky_of[2][2] = {{3, 1}, {2, 0}}, kx_of[4] = {1, 3, 0, 2};
  const int64_t per_parity = (int64_t)cout * 2 * cin * 4;
  float* packed = new float[(size_t)2 * per_parity];
  for (int py = 0; py < 2; ++py)
    for (int i = 0; i < bl.count; ++i) {
      float* dst = packed + py * per_parity + (int64_t)bl.co[i] * 2 * cin * 4;
      for (int r = 0; r < 2; ++r)
        for (int ci = 0; ci < cin; ++ci)
          for (int q = 0; q < 4; ++q)
            for (int c = 0; c < bl.size[i]; ++c)
              *dst++ = weight[(((int64_t)ci * cout + bl.co[i] + c) * 4 + ky_of[py][r]) * 4 + kx_of[q]];
    }
  const int total = batch * oh;
#pragma omp parallel num_threads(std::max(1, nthreads))
  {
    const int nt = omp_get_num_threads(), th = omp_get_thread_num();
    const int per = (total + nt - 1) / nt;
    const int r0 = std::min(total, th * per), r1 = std::min(total, r0 + per);
    float* ring = new_ring(3, cin, cs);
    int64_t held[3] = {INT64_MIN, INT64_MIN, INT64_MIN};
    for (int r = r0; r < r1; ++r) {
      const int b = r / oh, y = r % oh, py = y & 1;
      const int upper = py == 0 ? y / 2 - 1 : (y - 1) / 2;
      const float* rows[2];
      for (int q = 0; q < 2; ++q) {
        const int yy = upper + q;
        const int slot = ((yy % 3) + 3) % 3;
        const int64_t key = (int64_t)b * (height + 6) + yy + 3;
        float* dst = ring + (size_t)slot * cin * cs;
        if (held[slot] != key) {
          fill_row(pieces, npieces, b, yy, height, width, 1, 1, cs, 0, dst, cin);
          held[slot] = key;
        }
        rows[q] = dst;
      }
      float* orow = out + (int64_t)b * cout * osc + (int64_t)y * ow;
      for (int c0 = 0; c0 < width; c0 += CHUNK) {  // input-column chunks, as in row_all
        const int c1 = std::min(width, c0 + CHUNK);
        for (int i = 0; i < bl.count; ++i) {
          const float* w = packed + py * per_parity + (int64_t)bl.co[i] * 2 * cin * 4;
          float* o = orow + bl.co[i] * osc;
          switch (bl.size[i]) {
#define FADNET_DECONV(C, X) \
  case C: for (int i0 = c0; i0 < c1; i0 += LANES * X) deconv_block<C, X>(rows, cin, cs, i0, w, act, slope, osc, o, ow); break;
#if FADNET_LANES == 16  // 2 x COB x XT accumulators and 3 x XT loads: at most 22 of the 32 registers
            FADNET_DECONV(1, 4) FADNET_DECONV(2, 3) FADNET_DECONV(3, 2) FADNET_DECONV(4, 2)
#else  // at most 14 of the 16
            FADNET_DECONV(1, 2) FADNET_DECONV(2, 2) FADNET_DECONV(3, 1) FADNET_DECONV(4, 1)
#endif
#undef FADNET_DECONV
            default: break;
          }
        }
      }
    }
    delete[] ring;
  }
  delete[] packed;
  return 0;
}

// out: a contiguous (B, cout, Ho, Wo) tensor if `planar`, else a channels-last one, i.e. (B, Ho, Wo, cout) in
// memory; Ho = (H + 2*(k/2) - k) / stride + 1, likewise Wo. weight: (cout, k, k, cin) contiguous; bias: cout floats
// or null. act: 0 none, 1 relu, 2 leaky. Returns 0, or 1 for arguments it does not take (the caller falls back
// to the library convolution).
int fadnet_thin_conv(const Piece* pieces, int npieces, int batch, int height, int width, int k, int stride, const float* weight,
                     const float* bias, int cout, int act, float slope, float* out, int planar, int nthreads) {
  if (k < 1 || k > 15 || k % 2 == 0 || (stride != 1 && stride != 2) || cout < 1 || cout > 64 || npieces < 1) return 1;
  int cin = 0;
  for (int i = 0; i < npieces; ++i) cin += pieces[i].channels;
  const int pad = k / 2;
  const int oh = (height + 2 * pad - k) / stride + 1, ow = (width + 2 * pad - k) / stride + 1;
  // where channel c of output pixel (b, y, x) goes: out[b*image + y*orow + x*osx + c*osc]
  const int64_t image = (int64_t)oh * ow * cout;
  const int64_t osc = planar ? (int64_t)oh * ow : 1, osx = planar ? 1 : cout, orow = (int64_t)ow * osx;
  const int64_t slack = LANES * 6 + LANES;  // the widest block's overrun past the row
  const int64_t half = (width + 2 * pad + 1) / 2 + slack;
  const int64_t cs = stride == 1 ? width + 2 * pad + slack : 2 * half;
  const int total = batch * oh;
  // weight (cout, k, k, cin) -> per block: (k, k, cin, block size)
  float* packed = new float[(size_t)cout * k * k * cin];
  const Blocking bl = blocking(cout);
  for (int i = 0; i < bl.count; ++i)
    for (int tap = 0; tap < k * k * cin; ++tap)
      for (int c = 0; c < bl.size[i]; ++c)
        packed[(int64_t)bl.co[i] * k * k * cin + (int64_t)tap * bl.size[i] + c] = weight[(int64_t)(bl.co[i] + c) * k * k * cin + tap];
#pragma omp parallel num_threads(std::max(1, nthreads))
  {
    const int nt = omp_get_num_threads(), th = omp_get_thread_num();
    const int per = (total + nt - 1) / nt;
    const int r0 = std::min(total, th * per), r1 = std::min(total, r0 + per);
    const int slots = k + 1;  // one more than a row needs: a one-output layer computes two rows at a time
    float* ring = new_ring(slots, cin, cs);
    int64_t held[17];  // which input row each ring slot holds
    for (int s = 0; s < slots; ++s) held[s] = INT64_MIN;
    Taps t;
    t.k = k, t.cin = cin, t.cs = cs;
    for (int dx = 0; dx < k; ++dx) t.col[dx] = stride == 1 ? dx : (dx & 1) * half + (dx >> 1);
    for (int r = r0; r < r1;) {
      const int b = r / oh, y = r % oh;
      const int pair = cout == 1 && stride == 1 && r + 1 < r1 && y + 1 < oh;
      for (int dy = 0; dy < k + pair; ++dy) {
        const int yy = y * stride + dy - pad;
        const int slot = ((yy % slots) + slots) % slots;
        const int64_t key = (int64_t)b * (height + 2 * k) + yy + k;
        float* dst = ring + (size_t)slot * cin * cs;
        if (held[slot] != key) {
          fill_row(pieces, npieces, b, yy, height, width, pad, stride, cs, half, dst, cin);
          held[slot] = key;
        }
        t.rows[dy] = dst;
      }
      float* o = out + b * image + y * orow;
      if (pair) {
        for (int x0 = 0; x0 < ow; x0 += LANES * 6) pair_block<6>(t, x0, packed, bias ? bias[0] : 0.f, act, slope, o, o + orow, ow);
        r += 2;
      } else {
        row_all(t, packed, bias, act, slope, cout, osc, osx, o, ow);
        r += 1;
      }
    }
    delete[] ring;
  }
  delete[] packed;
  return 0;
}

}  // extern "C"

extern "C" {

// RB-NetS's inputs from RB-NetC's disparity: the right view warped to the left one (bilinear, zero
// padding, as F.grid_sample with align_corners=False on the released grid x' = (x - d) * 2/(W-1) - 1,
// y' = y * 2/(H-1) - 1) and the photometric error sqrt(sum_c (left - warped)^2 + 1e-8).
// left/right: (B, C, H, W) with strides (sb, sc, sy, sx); disparity: one channel, strides (db, dy, dx).
// warped: (B, C, H, W) contiguous; error: (B, 1, H, W) contiguous.
void fadnet_warp_error(const float* left, const int64_t* ls, const float* right, const int64_t* rs, const float* disparity,
                       const int64_t* ds, int batch, int channels, int height, int width, float* warped, float* error,
                       int nthreads) {
  const float gx_scale = 2.0f / (float)std::max(width - 1, 1), gy_scale = 2.0f / (float)std::max(height - 1, 1);
  const int64_t plane = (int64_t)height * width;
#pragma omp parallel for num_threads(std::max(1, nthreads)) schedule(static)
  for (int r = 0; r < batch * height; ++r) {
    const int b = r / height, y = r % height;
    // unnormalised as PyTorch's CPU grid_sample does it: g * size/2 + (size - 1)/2
    const float gy = (float)y * gy_scale - 1.0f;
    const float iy = gy * (0.5f * height) + 0.5f * (height - 1);
    const float fy0 = std::floor(iy);
    const int y0 = (int)fy0, y1 = y0 + 1;
    const float wy1 = iy - fy0, wy0 = 1.0f - wy1;
    const bool in0 = y0 >= 0 && y0 < height, in1 = y1 >= 0 && y1 < height;
    const float* drow = disparity + b * ds[0] + y * ds[1];
    float* erow = error + b * plane + (int64_t)y * width;
    for (int x = 0; x < width; ++x) {
      const float gx = ((float)x - drow[x * ds[2]]) * gx_scale - 1.0f;
      const float ix = gx * (0.5f * width) + 0.5f * (width - 1);
      const float fx0 = std::floor(ix);
      const int x0 = (int)fx0, x1 = x0 + 1;
      const float wx1 = ix - fx0, wx0 = 1.0f - wx1;
      const bool ix0 = x0 >= 0 && x0 < width, ix1 = x1 >= 0 && x1 < width;
      float sum = 0.f;
      for (int c = 0; c < channels; ++c) {
        const float* src = right + b * rs[0] + c * rs[1];
        float v = 0.f;  // in grid_sample's order: nw, ne, sw, se
        if (in0 && ix0) v += src[y0 * rs[2] + x0 * rs[3]] * (wx0 * wy0);
        if (in0 && ix1) v += src[y0 * rs[2] + x1 * rs[3]] * (wx1 * wy0);
        if (in1 && ix0) v += src[y1 * rs[2] + x0 * rs[3]] * (wx0 * wy1);
        if (in1 && ix1) v += src[y1 * rs[2] + x1 * rs[3]] * (wx1 * wy1);
        warped[(b * channels + c) * plane + (int64_t)y * width + x] = v;
        const float diff = left[b * ls[0] + c * ls[1] + y * ls[2] + x * ls[3]] - v;
        sum += diff * diff;
      }
      erow[x] = std::sqrt(sum + 1e-8f);
    }
  }
}

}  // extern "C"
