/*
 * glTF 2.0 animations sampled at one time (docs/scene-format.md,
 * "Animation"): every channel of every animation that targets a node's
 * translation, rotation or scale replaces that property of the node's
 * local transform with its sampler's value at `time` seconds. Samplers
 * interpolate as glTF says: STEP holds a key's value until the next key,
 * LINEAR interpolates translation and scale linearly and rotation by
 * spherical linear interpolation (the shorter arc), CUBICSPLINE is
 * glTF's Hermite spline over (in-tangent, value, out-tangent) triples,
 * the rotation normalised after. Before the first key the first value
 * holds, after the last the last. All animations of the file play at once
 * (Blender writes one per animated object); two channels on one property
 * of one node: the later wins, named in a warning. Morph-target weights
 * are named in a warning and not rendered; sparse animation accessors are
 * named in a warning and their channels not applied.
 *
 * The accessors' bytes come through gltf.c's reader (indices and bounds
 * were checked there before this runs); this file checks the animation
 * JSON itself: indices, paths, interpolation names, key counts against
 * GLTF_ANIM_KEYS_MAX, input times finite and increasing, output counts.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "internal.h"

/* Keys of one sampler: one per frame for half a day at 24 fps; more is
 * motion capture at a rate no renderer samples, and each key is read
 * (and held as doubles) once per frame compiled. */
#define GLTF_ANIM_KEYS_MAX (1u << 20)
/* Animations and channels of a file: each channel is sampled per frame. */
#define GLTF_ANIM_CHANNELS_MAX 65536u

static const cJSON *member(const cJSON *o, const char *k) {
  return cJSON_IsObject(o) ? cJSON_GetObjectItemCaseSensitive(o, k) : NULL;
}

/* The integer index `v` holds in [0, n), or -1 (a sentinel, not an error
 * code) when `v` is missing, not an integer or out of range. */
static int index_of(const cJSON *v, int n) {
  if (!cJSON_IsNumber(v) || v->valuedouble != floor(v->valuedouble) || v->valuedouble < 0 || v->valuedouble >= n)
    return -1;
  return (int)v->valuedouble;
}

static int anim_fail(char *why, const char *label, const char *part, const char *msg) {
  snprintf(why, IBPT_WHY_MAX, "%.80s: %.80s: %.200s", label, part, msg);
  return IBPT_EPARSE;
}

/* The value at `time` of a sampler of `n` keys at `in` with `comps`
 * components per value in `out` (3 per key for CUBICSPLINE). */
static void sample(const double *in, const double *out, size_t n, int comps, int interp, int is_rot, double time,
                   double *v) {
  size_t stride = interp == 2 ? 3u : 1u, mid = interp == 2 ? 1u : 0u;
  if (n == 1 || time <= in[0]) {
    memcpy(v, out + mid * comps, sizeof(double) * comps);
    return;
  }
  if (time >= in[n - 1]) {
    memcpy(v, out + ((n - 1) * stride + mid) * comps, sizeof(double) * comps);
    return;
  }
  size_t lo = 0, hi = n - 1; /* in[lo] <= time < in[hi] */
  while (hi - lo > 1) {
    size_t m = lo + (hi - lo) / 2;
    if (in[m] <= time) lo = m;
    else hi = m;
  }
  const double *a = out + (lo * stride + mid) * comps, *b = out + (hi * stride + mid) * comps;
  double dt = in[hi] - in[lo], u = (time - in[lo]) / dt;
  if (interp == 1) { /* STEP */
    memcpy(v, a, sizeof(double) * comps);
    return;
  }
  if (interp == 2) { /* CUBICSPLINE: a's out-tangent, b's in-tangent */
    const double *ta = out + (lo * 3 + 2) * comps, *tb = out + (hi * 3) * comps;
    double u2 = u * u, u3 = u2 * u;
    for (int i = 0; i < comps; i++)
      v[i] = (2 * u3 - 3 * u2 + 1) * a[i] + (u3 - 2 * u2 + u) * dt * ta[i] + (-2 * u3 + 3 * u2) * b[i] +
             (u3 - u2) * dt * tb[i];
  } else if (is_rot) { /* slerp, the shorter arc */
    double d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3], sb = 1;
    if (d < 0) d = -d, sb = -1;
    double wa = 1 - u, wb = u;
    if (d < 1 - 1e-9) {
      double th = acos(d > 1 ? 1 : d), s = sin(th);
      wa = sin((1 - u) * th) / s;
      wb = sin(u * th) / s;
    }
    for (int i = 0; i < 4; i++) v[i] = wa * a[i] + sb * wb * b[i];
  } else {
    for (int i = 0; i < comps; i++) v[i] = a[i] + u * (b[i] - a[i]);
  }
  if (is_rot) {
    double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]);
    for (int i = 0; i < 4; i++) v[i] = l > 0 ? v[i] / l : (i == 3);
  }
}

/* Samples every animation of `root` at `time`; see internal.h. */
int ibpt_gltf_animate(const cJSON *root, int n_nodes, int n_accessors, double time, ibpt_gltf_read_fn read,
                      void *ctx, ibpt_gltf_trs_t *trs, ibpt_scene_desc_t *desc, const char *label, char *why) {
  const cJSON *anims = member(root, "animations");
  if (anims == NULL) return 0;
  if (!cJSON_IsArray(anims)) return anim_fail(why, label, "animations", "must be an array");
  char part[96];
  unsigned channels = 0;
  int ai = 0;
  for (const cJSON *an = anims->child; an; an = an->next, ai++) {
    snprintf(part, sizeof(part), "animations[%d]", ai);
    const cJSON *chs = member(an, "channels"), *sms = member(an, "samplers");
    if (!cJSON_IsArray(chs) || !cJSON_IsArray(sms))
      return anim_fail(why, label, part, "needs \"channels\" and \"samplers\" arrays");
    int n_samplers = cJSON_GetArraySize(sms), ci = 0;
    for (const cJSON *ch = chs->child; ch; ch = ch->next, ci++) {
      snprintf(part, sizeof(part), "animations[%d].channels[%d]", ai, ci);
      if (++channels > GLTF_ANIM_CHANNELS_MAX) {
        snprintf(why, IBPT_WHY_MAX, "%.80s: animations: more than %u channels (GLTF_ANIM_CHANNELS_MAX)", label,
                 GLTF_ANIM_CHANNELS_MAX);
        return IBPT_ETOOBIG;
      }
      const cJSON *tg = member(ch, "target");
      int si = index_of(member(ch, "sampler"), n_samplers);
      if (si < 0) return anim_fail(why, label, part, "\"sampler\" must be a sampler index of its animation");
      const cJSON *pv = member(tg, "path");
      const char *path = cJSON_IsString(pv) ? pv->valuestring : NULL;
      if (path == NULL) return anim_fail(why, label, part, "\"target.path\" must be a string");
      if (member(tg, "node") == NULL) continue; /* glTF: ignored (an extension's target) */
      int ni = index_of(member(tg, "node"), n_nodes);
      if (ni < 0) return anim_fail(why, label, part, "\"target.node\" must be a node index");
      int prop = !strcmp(path, "translation") ? 0 : !strcmp(path, "rotation") ? 1 : !strcmp(path, "scale") ? 2 : -1;
      if (prop < 0) {
        if (strcmp(path, "weights") != 0)
          return anim_fail(why, label, part, "\"target.path\" must be translation, rotation, scale or weights");
        ibpt_scene_desc_warn(desc, "%.100s: morph-target weight animations are not rendered", label);
        continue;
      }
      const cJSON *sm = cJSON_GetArrayItem(sms, si);
      snprintf(part, sizeof(part), "animations[%d].samplers[%d]", ai, si);
      const cJSON *ip = member(sm, "interpolation");
      const char *iname = ip == NULL ? "LINEAR" : cJSON_IsString(ip) ? ip->valuestring : "";
      int interp = !strcmp(iname, "LINEAR") ? 0 : !strcmp(iname, "STEP") ? 1 : !strcmp(iname, "CUBICSPLINE") ? 2 : -1;
      if (interp < 0) return anim_fail(why, label, part, "\"interpolation\" must be LINEAR, STEP or CUBICSPLINE");
      int ia = index_of(member(sm, "input"), n_accessors), oa = index_of(member(sm, "output"), n_accessors);
      if (ia < 0 || oa < 0) return anim_fail(why, label, part, "\"input\" and \"output\" must be accessor indices");
      int comps = prop == 1 ? 4 : 3;
      double *in = NULL, *out = NULL;
      size_t n_in = 0, n_out = 0;
      int err = read(ctx, ia, 1, GLTF_ANIM_KEYS_MAX, &in, &n_in, why);
      if (err == 0) err = read(ctx, oa, comps, 3u * GLTF_ANIM_KEYS_MAX, &out, &n_out, why);
      if (err > 0) { /* not readable here (named in a warning): the node keeps its transform */
        free(in);
        free(out);
        continue;
      }
      if (err < 0) {
        free(in);
        free(out);
        return err;
      }
      const char *bad = NULL;
      if (n_in == 0) bad = "its input has no key";
      for (size_t k = 0; k < n_in && !bad; k++)
        if (!isfinite(in[k]) || (k > 0 && !(in[k] > in[k - 1]))) bad = "its input times must be finite and increasing";
      if (!bad && n_out != n_in * (interp == 2 ? 3u : 1u))
        bad = "its output must hold one value per key (three for CUBICSPLINE)";
      for (size_t k = 0; k < n_out * comps && !bad; k++)
        if (!(fabs(out[k]) <= IBPT_SCENE_COORD_MAX)) bad = "its output values must be finite";
      if (bad) {
        free(in);
        free(out);
        return anim_fail(why, label, part, bad);
      }
      ibpt_gltf_trs_t *t = &trs[ni];
      double *dst = prop == 0 ? t->t : prop == 1 ? t->r : t->s;
      if (t->has & (1u << prop))
        ibpt_scene_desc_warn(desc, "%.100s: two animation channels drive one property of a node; the later wins",
                             label);
      sample(in, out, n_in, comps, interp, prop == 1, time, dst);
      t->has |= 1u << prop;
      free(in);
      free(out);
    }
  }
  return 0;
}
