/*
 * The client side of the render farm: a small HTTP wrapper that talks to
 * `ibpt-daemon` (docs/http-api.md), the scene bundler that packs a scene
 * and its mesh files for upload, and the `ibpt` command line on top of
 * both. Functions return 0 or a negative IBPT_E* code and, where a user
 * needs more than a code, fill an ibpt_diag_t with a sentence.
 */
#ifndef IBPT_CLIENT_H
#define IBPT_CLIENT_H

#include <signal.h>
#include <stddef.h>
#include <stdio.h>

#include "ibpt/base.h"

/* Where the daemon listens unless --daemon or IBPT_DAEMON say otherwise. */
#define IBPT_CLIENT_DEFAULT_DAEMON "http://127.0.0.1:7070"

/*
 * Caps on what the client accepts or builds. A JSON reply is a job or a
 * list of them: 16 MiB is thousands of jobs. An image is at most
 * IBPT_FILM_MAX squared pixels, but a 1 GiB EXR (a 16k x 16k film in half
 * floats with three layers is about that) is as much as a command line
 * tool should hold in memory. A bundle holds the scene JSON (16 MiB cap)
 * and its meshes (512 MiB cap each); 1 GiB in all keeps the upload in
 * memory without surprising anyone.
 */
#define IBPT_CLIENT_JSON_MAX ((size_t)16 << 20)
#define IBPT_CLIENT_IMAGE_MAX ((size_t)1 << 30)
#define IBPT_CLIENT_BUNDLE_MAX ((size_t)1 << 30)

/* How long a connection may take to open; replies take up to the overall
 * timeout that ibpt_http_conf_t sets. */
#define IBPT_HTTP_CONNECT_TIMEOUT_MS 5000L

/*
 * Initialises and releases libcurl's global state. Call
 * ibpt_http_global_init() once before any other ibpt_http_* call and
 * before threads start; ibpt_http_global_cleanup() once at the end.
 * Returns 0 or IBPT_EIO.
 */
int ibpt_http_global_init(void);
void ibpt_http_global_cleanup(void);

/* How to reach the daemon. Strings are copied by ibpt_http_open(). */
typedef struct {
  const char *base_url;  /* "http://host:port"; a missing scheme means http:// */
  const char *token;     /* bearer token sent as "Authorization: Bearer ..."; NULL: none */
  long timeout_ms;       /* overall limit per request; 0: none */
  /* When non-NULL and set non-zero (by a signal handler, say), a running
   * request stops and returns IBPT_EINTR. Kept, not owned. */
  const volatile sig_atomic_t *cancel;
} ibpt_http_conf_t;

/* A connection to the daemon (one libcurl handle, reused across calls so
 * that polling keeps its TCP connection). */
typedef struct ibpt_http ibpt_http_t;

/*
 * A reply. `body` is malloc'ed, always NUL-terminated (not counted in
 * `len`) and owned by the response: free with ibpt_http_response_free().
 */
typedef struct {
  long status;            /* HTTP status code */
  char *body;
  size_t len;
  char content_type[128]; /* the Content-Type header, "" when none */
} ibpt_http_response_t;

/*
 * Opens a handle for `conf`. On success `*out` owns a copy of the strings
 * and must be closed with ibpt_http_close(). Returns 0, IBPT_EINVAL (no
 * URL, or a token or URL with control characters) or IBPT_ENOMEM/IBPT_EIO.
 */
int ibpt_http_open(const ibpt_http_conf_t *conf, ibpt_http_t **out, ibpt_diag_t *diag);

/* Closes a handle; NULL-safe. */
void ibpt_http_close(ibpt_http_t *h);

/* The daemon's base URL as normalised by ibpt_http_open(); owned by `h`. */
const char *ibpt_http_base_url(const ibpt_http_t *h);

/*
 * Sends `method` ("GET", "POST" or "DELETE") to `path` (which starts with '/' and
 * carries any query string, already escaped) on the daemon. A POST sends
 * `body_len` bytes of `body` (NULL: empty) with `content_type` (NULL:
 * none). The reply may have at most `max_reply` bytes.
 *
 * Returns 0 whenever the daemon answered, whatever the status; the caller
 * then owns `*resp`. Otherwise `*resp` is left empty and the call returns
 * IBPT_EIO when the daemon cannot be reached or the transfer broke off
 * ("cannot reach daemon at URL: <curl's reason>"), IBPT_ETOOBIG when the
 * reply exceeds `max_reply`, IBPT_EINTR when the cancel flag was raised,
 * IBPT_ENOMEM, or IBPT_EINVAL.
 */
int ibpt_http_request(ibpt_http_t *h, const char *method, const char *path,
                      const char *content_type, const void *body, size_t body_len,
                      size_t max_reply, ibpt_http_response_t *resp, ibpt_diag_t *diag);

/* Gets each chunk of a streamed body as it arrives; non-zero stops it. */
typedef int (*ibpt_http_data_cb)(void *user, const char *data, size_t len);

/*
 * GETs `path` as a stream (Server-Sent Events): once the status is 200,
 * every chunk of the body goes to `cb` as it arrives. There is no overall
 * timeout; a stream silent for `idle_s` seconds breaks off. Sets *status
 * (0 when no reply came). Returns 0 when the daemon answered and the
 * stream ended (the daemon closed it, `cb` stopped it, or the status was
 * not 200: the body is then dropped), IBPT_EIO when it cannot be reached
 * or the stream broke off, IBPT_EINTR on the cancel flag, IBPT_ENOMEM or
 * IBPT_EINVAL.
 */
int ibpt_http_stream(ibpt_http_t *h, const char *path, long idle_s, ibpt_http_data_cb cb, void *user,
                     long *status, ibpt_diag_t *diag);

/* Frees the body and zeroes `resp`; NULL-safe. */
void ibpt_http_response_free(ibpt_http_response_t *resp);

/*
 * Writes into `out` (of `size` bytes, NUL-terminated, truncated to fit) a
 * one-line reason for a failed reply: the "error" string of a JSON body,
 * else the first line of a text body, else "HTTP <status>". Control
 * characters become '?', so the text is safe for a terminal. Returns `out`.
 */
char *ibpt_http_error_message(const ibpt_http_response_t *resp, char *out, size_t size);

/*
 * Whether a token found in a local daemon's data folder may be sent to
 * `url`: 1 when the URL's host is loopback (127.0.0.0/8, ::1, localhost)
 * and its scheme and port are those of the daemon that owns the folder,
 * as that daemon wrote them in `addr_line` (the first line of
 * DIR/daemon.addr, see IBPT_DAEMON_ADDR_FILE, listening on loopback or on
 * every address); 0 otherwise, with the reason in `why` (`why_size`
 * bytes). A token is a credential: anything that cannot be shown to be
 * its own daemon does not get it.
 */
int ibpt_http_token_owner_ok(const char *url, const char *addr_line, char *why, size_t why_size);

/*
 * A scene ready for upload. `body` is malloc'ed and owned by the bundle
 * (free with ibpt_bundle_free()); `content_type` is a static string,
 * "application/json" when the scene names no mesh files (the body is the
 * scene file as it is) and "application/x-tar" otherwise.
 */
typedef struct {
  ibpt_buf_t body;
  const char *content_type;
  size_t num_meshes; /* distinct mesh files in the tar; 0 for JSON */
} ibpt_bundle_t;

/* The name of the scene inside a tar bundle. */
#define IBPT_BUNDLE_SCENE_NAME "scene.json"

/*
 * Checks a mesh path as a bundle stores it: not empty, relative (no
 * leading '/'), no ".." component, not the scene entry's own name, no
 * control characters. Returns 0 or IBPT_ESCENE with a reason in `diag`
 * that begins with `where` (e.g. "shapes[3].file").
 */
int ibpt_bundle_check_path(const char *file, const char *where, ibpt_diag_t *diag);

/*
 * Reads the scene at `scene_path` and packs it for POST /api/v1/jobs: a
 * scene without meshes as its JSON, otherwise a tar (pax/ustar) holding
 * "scene.json" (the file as it is) and every mesh file that a shape of
 * type "mesh" names, under the very path the scene uses, each once, as
 * regular files with mode 0644 and time 0 (the same scene gives the same
 * bytes). Mesh paths resolve against the scene's folder and must pass
 * ibpt_bundle_check_path(); each must be a regular file of at most
 * IBPT_MESH_FILE_MAX bytes, and the whole body at most `cap` bytes.
 *
 * Only "shapes[i].type" and "shapes[i].file" are read; validating the rest
 * is ibpt_scene_load()'s job. On success `*out` owns the body. Returns 0,
 * IBPT_EIO (a file that cannot be read), IBPT_EPARSE (not JSON),
 * IBPT_ESCENE (a refused path), IBPT_ETOOBIG, IBPT_ENOMEM or IBPT_EINVAL.
 */
int ibpt_bundle_build(const char *scene_path, size_t cap, ibpt_bundle_t *out,
                      ibpt_diag_t *diag);

/* Frees the body and zeroes the bundle; NULL-safe. */
void ibpt_bundle_free(ibpt_bundle_t *b);

/*
 * Runs the `ibpt` command line (`argv[0]` is the program name) with its
 * output on `out` and diagnostics and progress on `err`. Returns the
 * process exit status: 0 success, 1 failure (a daemon error, a failed or
 * cancelled job, an unreachable daemon), 2 a usage error, 130 interrupted
 * by SIGINT. The caller must have called ibpt_http_global_init().
 */
int ibpt_client_run(int argc, char **argv, FILE *out, FILE *err);

#endif
