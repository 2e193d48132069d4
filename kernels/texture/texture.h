/*
 * Texture lookups of PBR materials: a triangle's UVs at a hit, the
 * KHR_texture_transform, wrap modes, bilinear filtering and the decoding
 * of every texel format (8-bit sRGB or linear, half float, RGBE). All
 * indices were checked by the blob validation; coordinates are reduced to
 * one period before they become integers, so no UV (however large) makes
 * a texel index leave its texture.
 */
#ifndef IBPT_TEXTURE_TEXTURE_H
#define IBPT_TEXTURE_TEXTURE_H

#include "../util/math.h"
#include "../util/scene_view.h"
#ifndef IBPT_KERNEL_CODE
#include <string.h>
#endif

/* Bits to float, both sides. */
IBPT_DEVICE float tex_bits_float(ibpt_u32 b) {
#ifdef IBPT_KERNEL_CODE
  return as_float(b);
#else
  float f;
  memcpy(&f, &b, sizeof(f));
  return f;
#endif
}

/* IEEE half to float (denormals, infinities and NaN included). */
IBPT_DEVICE float tex_half(ibpt_u32 h) {
  ibpt_u32 sign = (h & 0x8000u) << 16, e = (h >> 10) & 0x1fu, m = h & 0x3ffu;
  float v;
  if (e == 0) v = (float)m * (1.0f / 16777216.0f); /* m * 2^-24 */
  else if (e == 31) v = tex_bits_float(0x7f800000u | (m << 13));
  else v = tex_bits_float(((e + 112u) << 23) | (m << 13));
  return sign ? -v : v;
}

/* The sRGB transfer curve decoded (IEC 61966-2-1) for each 8-bit code,
 * c / 12.92 up to 0.04045 and ((c + 0.055) / 1.055)^2.4 above: a table
 * (generated in double precision) instead of three pow() per texel. */
#ifdef IBPT_KERNEL_CODE
__constant
#endif
static const float tex_srgb_lut[256] = {
    0.0f, 0.000303526984f, 0.000607053967f, 0.000910580951f, 0.00121410793f, 0.00151763492f, 0.0018211619f, 0.00212468888f,
    0.00242821587f, 0.00273174285f, 0.00303526984f, 0.00334653576f, 0.00367650732f, 0.00402471702f, 0.00439144204f, 0.00477695348f,
    0.0051815167f, 0.00560539162f, 0.00604883302f, 0.00651209079f, 0.00699541019f, 0.00749903204f, 0.00802319299f, 0.00856812562f,
    0.0091340587f, 0.00972121732f, 0.010329823f, 0.010960094f, 0.0116122452f, 0.0122864884f, 0.0129830323f, 0.013702083f,
    0.0144438436f, 0.0152085144f, 0.0159962934f, 0.0168073758f, 0.0176419545f, 0.0185002201f, 0.019382361f, 0.0202885631f,
    0.0212190104f, 0.0221738848f, 0.0231533662f, 0.0241576324f, 0.0251868596f, 0.0262412219f, 0.0273208916f, 0.0284260395f,
    0.0295568344f, 0.0307134437f, 0.0318960331f, 0.0331047666f, 0.0343398068f, 0.0356013149f, 0.0368894504f, 0.0382043716f,
    0.0395462353f, 0.0409151969f, 0.0423114106f, 0.0437350293f, 0.0451862044f, 0.0466650863f, 0.0481718242f, 0.049706566f,
    0.0512694584f, 0.052860647f, 0.0544802764f, 0.05612849f, 0.0578054302f, 0.0595112382f, 0.0612460542f, 0.0630100177f,
    0.0648032667f, 0.0666259386f, 0.0684781698f, 0.0703600957f, 0.0722718507f, 0.0742135684f, 0.0761853815f, 0.0781874218f,
    0.0802198203f, 0.0822827071f, 0.0843762115f, 0.086500462f, 0.0886555863f, 0.0908417112f, 0.0930589628f, 0.0953074666f,
    0.0975873471f, 0.0998987282f, 0.102241733f, 0.104616484f, 0.107023103f, 0.109461711f, 0.111932428f, 0.114435374f,
    0.116970668f, 0.119538428f, 0.122138772f, 0.124771818f, 0.12743768f, 0.130136477f, 0.132868322f, 0.13563333f,
    0.138431615f, 0.141263291f, 0.144128471f, 0.147027266f, 0.14995979f, 0.152926152f, 0.155926464f, 0.158960835f,
    0.162029376f, 0.165132195f, 0.1682694f, 0.171441101f, 0.174647404f, 0.177888416f, 0.181164244f, 0.184474995f,
    0.187820772f, 0.191201683f, 0.19461783f, 0.19806932f, 0.201556254f, 0.205078736f, 0.20863687f, 0.212230757f,
    0.2158605f, 0.2195262f, 0.223227957f, 0.226965874f, 0.230740049f, 0.234550582f, 0.238397574f, 0.242281122f,
    0.246201327f, 0.250158285f, 0.254152094f, 0.258182853f, 0.262250658f, 0.266355605f, 0.270497791f, 0.274677312f,
    0.278894263f, 0.28314874f, 0.287440838f, 0.29177065f, 0.296138271f, 0.300543794f, 0.304987314f, 0.309468923f,
    0.313988713f, 0.318546778f, 0.323143209f, 0.327778098f, 0.332451536f, 0.337163615f, 0.341914425f, 0.346704056f,
    0.3515326f, 0.356400144f, 0.36130678f, 0.366252596f, 0.37123768f, 0.376262123f, 0.381326011f, 0.386429434f,
    0.391572478f, 0.396755231f, 0.40197778f, 0.407240212f, 0.412542613f, 0.417885071f, 0.42326767f, 0.428690497f,
    0.434153636f, 0.439657174f, 0.445201195f, 0.450785783f, 0.456411023f, 0.462077f, 0.467783796f, 0.473531496f,
    0.479320183f, 0.48514994f, 0.49102085f, 0.496932995f, 0.502886458f, 0.508881321f, 0.514917665f, 0.520995573f,
    0.527115126f, 0.533276404f, 0.539479489f, 0.545724461f, 0.552011402f, 0.55834039f, 0.564711506f, 0.571124829f,
    0.57758044f, 0.584078418f, 0.590618841f, 0.597201788f, 0.603827339f, 0.610495571f, 0.617206562f, 0.623960392f,
    0.630757136f, 0.637596874f, 0.644479682f, 0.651405637f, 0.658374817f, 0.665387298f, 0.672443157f, 0.67954247f,
    0.686685312f, 0.693871761f, 0.701101892f, 0.70837578f, 0.715693501f, 0.723055129f, 0.73046074f, 0.737910409f,
    0.74540421f, 0.752942217f, 0.760524505f, 0.768151147f, 0.775822218f, 0.783537792f, 0.79129794f, 0.799102738f,
    0.806952258f, 0.814846572f, 0.822785754f, 0.830769877f, 0.838799012f, 0.846873232f, 0.854992608f, 0.863157213f,
    0.871367119f, 0.879622397f, 0.887923118f, 0.896269353f, 0.904661174f, 0.913098652f, 0.921581856f, 0.930110858f,
    0.938685728f, 0.947306537f, 0.955973353f, 0.964686248f, 0.97344529f, 0.98225055f, 0.991102097f, 1.0f,
};

/* Texel (x, y) of texture `t` as linear RGB; alpha in `*a`. */
IBPT_DEVICE vec3 tex_texel(const scene_t *sc, IBPT_GLOBAL const ibpt_texture_t *t, ibpt_u32 x,
                           ibpt_u32 y, float *a) {
  ibpt_u32 i = y * t->width + x;
  IBPT_GLOBAL const ibpt_u32 *w = (IBPT_GLOBAL const ibpt_u32 *)(scene_texels(sc) + t->offset);
  if (t->format == IBPT_TEX_RGBA16F) {
    ibpt_u32 lo = w[2 * i], hi = w[2 * i + 1];
    *a = tex_half(hi >> 16);
    return v3(tex_half(lo & 0xffffu), tex_half(lo >> 16), tex_half(hi & 0xffffu));
  }
  ibpt_u32 p = w[i];
  float r = (float)(p & 0xffu), g = (float)((p >> 8) & 0xffu), b = (float)((p >> 16) & 0xffu);
  ibpt_u32 e = p >> 24;
  if (t->format == IBPT_TEX_RGBE) {
    *a = 1.0f;
    /* R * 2^(e - 136): the exponent field is biased by 128, the mantissas are 8 bits. */
    float f = e == 0 ? 0.0f : tex_bits_float(((e > 9u ? e - 9u : 0u)) << 23);
    return v3(r * f, g * f, b * f);
  }
  const float k = 1.0f / 255.0f;
  *a = (float)e * k;
  if (t->format == IBPT_TEX_RGBA8_SRGB)
    return v3(tex_srgb_lut[p & 0xffu], tex_srgb_lut[(p >> 8) & 0xffu], tex_srgb_lut[(p >> 16) & 0xffu]);
  return v3(r * k, g * k, b * k);
}

/* One coordinate reduced by the wrap mode to about [0, 1] (clamp to a
 * little beyond, which the texel clamp then handles). */
IBPT_DEVICE float tex_wrap_coord(float u, ibpt_u32 mode) {
  if (mode == IBPT_WRAP_CLAMP) return ibpt_clamp(u, -1.0f, 2.0f);
  if (mode == IBPT_WRAP_MIRROR) {
    float m = u - 2.0f * ibpt_floor(0.5f * u); /* [0, 2) */
    return m;
  }
  return u - ibpt_floor(u);
}

/* Texel index `i` (any integer within a few periods) wrapped into [0, n). */
IBPT_DEVICE ibpt_u32 tex_wrap_index(int i, ibpt_u32 n, ibpt_u32 mode) {
  int ni = (int)n;
  if (mode == IBPT_WRAP_CLAMP) return (ibpt_u32)(i < 0 ? 0 : (i >= ni ? ni - 1 : i));
  if (mode == IBPT_WRAP_MIRROR) {
    int m = ((i % (2 * ni)) + 2 * ni) % (2 * ni);
    return (ibpt_u32)(m < ni ? m : 2 * ni - 1 - m);
  }
  return (ibpt_u32)(((i % ni) + ni) % ni);
}

/*
 * The bilinear lookup of reference `r` at texture coordinates (u, v):
 * linear RGB, alpha in `*a`. A reference without a texture gives white.
 */
IBPT_DEVICE vec3 tex_lookup(const scene_t *sc, IBPT_GLOBAL const ibpt_texref_t *r, float u, float v,
                            float *a) {
  *a = 1.0f;
  if (r->texture == IBPT_NO_INDEX) return v3_splat(1.0f);
  IBPT_GLOBAL const ibpt_texture_t *t = &scene_textures(sc)[r->texture];
  float tu = r->m[0] * u + r->m[1] * v + r->m[2];
  float tv = r->m[3] * u + r->m[4] * v + r->m[5];
  if (!ibpt_isfinite(tu)) tu = 0.0f;
  if (!ibpt_isfinite(tv)) tv = 0.0f;
  /* Texel centres at (i + 0.5) / width; glTF's v grows down the image. */
  float x = tex_wrap_coord(tu, r->wrap_s) * (float)t->width - 0.5f;
  float y = tex_wrap_coord(tv, r->wrap_t) * (float)t->height - 0.5f;
  float fx = ibpt_floor(x), fy = ibpt_floor(y);
  float ax = x - fx, ay = y - fy;
  int ix = (int)fx, iy = (int)fy;
  ibpt_u32 x0 = tex_wrap_index(ix, t->width, r->wrap_s), x1 = tex_wrap_index(ix + 1, t->width, r->wrap_s);
  ibpt_u32 y0 = tex_wrap_index(iy, t->height, r->wrap_t), y1 = tex_wrap_index(iy + 1, t->height, r->wrap_t);
  float a00, a10, a01, a11;
  vec3 c00 = tex_texel(sc, t, x0, y0, &a00), c10 = tex_texel(sc, t, x1, y0, &a10);
  vec3 c01 = tex_texel(sc, t, x0, y1, &a01), c11 = tex_texel(sc, t, x1, y1, &a11);
  float w00 = (1.0f - ax) * (1.0f - ay), w10 = ax * (1.0f - ay), w01 = (1.0f - ax) * ay, w11 = ax * ay;
  *a = a00 * w00 + a10 * w10 + a01 * w01 + a11 * w11;
  return v3_add(v3_add(v3_scale(c00, w00), v3_scale(c10, w10)),
                v3_add(v3_scale(c01, w01), v3_scale(c11, w11)));
}

/* The UV record of triangle `tri`, or NULL when it has none. */
IBPT_DEVICE IBPT_GLOBAL const ibpt_tri_uv_t *tex_tri_uv(const scene_t *sc,
                                                       IBPT_GLOBAL const ibpt_triangle_t *tri) {
  if (tri->normals == IBPT_NO_INDEX) return 0;
  ibpt_u32 ui = scene_normals(sc)[tri->normals].uv;
  return ui == IBPT_NO_INDEX ? 0 : &scene_uvs(sc)[ui];
}

/* Interpolated UVs at barycentrics (bu, bv); (0, 0) without a record. */
IBPT_DEVICE void tex_uv_at(IBPT_GLOBAL const ibpt_tri_uv_t *uv, float bu, float bv, float *u,
                           float *v) {
  *u = 0.0f;
  *v = 0.0f;
  if (!uv) return;
  float w = 1.0f - bu - bv;
  *u = w * uv->uv[0][0] + bu * uv->uv[1][0] + bv * uv->uv[2][0];
  *v = w * uv->uv[0][1] + bu * uv->uv[1][1] + bv * uv->uv[2][1];
}

/*
 * Whether a ray keeps its hit on triangle `ref` at (bu, bv): 0 where a
 * PBR material's alpha (base colour factor times texture) lies below the
 * cutoff of its MASK or BLEND mode. Called by traversal for every
 * triangle hit when the scene has cut-outs.
 */
IBPT_DEVICE int tex_hit_kept(const scene_t *sc, ibpt_u32 ref, float bu, float bv) {
  IBPT_GLOBAL const ibpt_triangle_t *tri = &scene_triangles(sc)[ref];
  IBPT_GLOBAL const ibpt_material_t *m = &scene_materials(sc)[tri->material];
  if (m->type != IBPT_MAT_PBR) return 1;
  IBPT_GLOBAL const ibpt_pbr_t *p = &scene_pbr(sc)[m->pbr];
  if (p->alpha_mode == IBPT_ALPHA_OPAQUE) return 1;
  float u, v, a;
  tex_uv_at(tex_tri_uv(sc, tri), bu, bv, &u, &v);
  (void)tex_lookup(sc, &p->tex[IBPT_TEXSLOT_BASE], u, v, &a);
  return a * p->base_color[3] >= p->alpha_cutoff;
}

#endif
