/*
 * Job images off the loop thread: a snapshot of the normalised image is
 * taken on the loop (a pass over the sums), and EXR encoding and file
 * writes run in libuv's thread pool.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "ibpt/image.h"
#include "internal.h"
#include "state_file.h"


image_snapshot_t *image_snapshot(daemon_t *d, const job_t *j) {
  image_snapshot_t *s = calloc(1, sizeof(*s));
  if (!s) return NULL;
  size_t n = (size_t)j->width * j->height * 3;
  s->width = (int)j->width;
  s->height = (int)j->height;
  s->rgb = malloc(n * sizeof(float));
  s->pt = j->ratio[0] ? malloc(n * sizeof(float)) : NULL;
  s->lt = j->ratio[1] ? malloc(n * sizeof(float)) : NULL;
  if (!s->rgb || (j->ratio[0] && !s->pt) || (j->ratio[1] && !s->lt)) {
    image_snapshot_free(s);
    return NULL;
  }
  job_image(j, s->rgb, s->pt, s->lt);
  s->spp[0] = j->merged[0];
  s->spp[1] = j->merged[1];
  s->seed = j->seed;
  snprintf(s->technique, sizeof(s->technique), "%s",
           j->technique == 0 ? "pt" : j->technique == 1 ? "lt" : "ibpt");
  snprintf(s->name, sizeof(s->name), "%s", j->name);
  snprintf(s->seconds, sizeof(s->seconds), "%.3f", job_elapsed(d, j));
  snprintf(s->job, sizeof(s->job), "%llu", (unsigned long long)j->id);
  return s;
}

void image_snapshot_free(image_snapshot_t *s) {
  if (!s) return;
  free(s->rgb);
  free(s->pt);
  free(s->lt);
  free(s);
}

int image_write_exr(const image_snapshot_t *s, const char *path, ibpt_diag_t *diag) {
  ibpt_exr_layer_t layers[3];
  int nl = 0;
  layers[nl++] = (ibpt_exr_layer_t){"", s->rgb};
  if (s->pt) layers[nl++] = (ibpt_exr_layer_t){"pt", s->pt};
  if (s->lt) layers[nl++] = (ibpt_exr_layer_t){"lt", s->lt};
  ibpt_exr_attr_t attrs[] = {
      {"ibpt.spp_pt", 1, (int)s->spp[0], NULL},
      {"ibpt.spp_lt", 1, (int)s->spp[1], NULL},
      {"ibpt.technique", 0, 0, s->technique},
      {"ibpt.seed", 1, (int)s->seed, NULL},
      {"ibpt.scene", 0, 0, s->name},
      {"ibpt.render_seconds", 0, 0, s->seconds},
      {"ibpt.version", 0, 0, IBPT_VERSION},
      {"ibpt.job", 0, 0, s->job},
  };
  return ibpt_exr_write(path, s->width, s->height, layers, nl, attrs,
                        (int)(sizeof(attrs) / sizeof(attrs[0])), diag);
}

typedef struct {
  uv_work_t req;
  image_snapshot_t *snap;
  char path[600];
  int err;
  ibpt_diag_t diag;
} final_work_t;

static void final_work(uv_work_t *req) {
  final_work_t *w = req->data;
  char dir[600];
  snprintf(dir, sizeof(dir), "%s", w->path);
  char *slash = strrchr(dir, '/');
  if (slash) *slash = '\0';
  ibpt_mkdir_p(dir);
  char tmp[620];
  snprintf(tmp, sizeof(tmp), "%s.tmp", w->path);
  w->err = image_write_exr(w->snap, tmp, &w->diag);
  if (!w->err && state_file_commit(tmp, w->path) != 0)
    w->err = ibpt_diag_set(&w->diag, IBPT_EIO, "cannot make it durable: %s", strerror(errno));
}

static void final_after(uv_work_t *req, int status) {
  final_work_t *w = req->data;
  if (status == 0 && w->err) fprintf(stderr, "writing %s failed: %s\n", w->path, w->diag.msg);
  else if (status == 0) fprintf(stderr, "wrote %s\n", w->path);
  image_snapshot_free(w->snap);
  free(w);
}

void job_write_final_async(daemon_t *d, job_t *j) {
  final_work_t *w = calloc(1, sizeof(*w));
  if (!w) return;
  w->snap = image_snapshot(d, j);
  if (!w->snap) {
    free(w);
    return;
  }
  snprintf(w->path, sizeof(w->path), "%s/state/final.exr", j->dir);
  w->req.data = w;
  if (uv_queue_work(d->loop, &w->req, final_work, final_after) != 0) {
    image_snapshot_free(w->snap);
    free(w);
  }
}
