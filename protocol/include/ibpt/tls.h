/*
 * TLS over buffers, for the worker port (protocol/tls_buf.c, OpenSSL):
 * the caller moves ciphertext between the network and an ibpt_tls_t, and
 * gets plaintext through a callback. No sockets are touched.
 */
#ifndef IBPT_TLS_H
#define IBPT_TLS_H

#include <stddef.h>

#include "ibpt/error.h"

typedef struct ibpt_tls ibpt_tls_t;

/* Contexts (SSL_CTX), freed with ibpt_tls_context_free. A server context
 * loads a PEM certificate chain and key; a client context verifies the
 * peer against `ca_file` (NULL: the system's CAs). TLS 1.2 or newer. */
void *ibpt_tls_server_context(const char *cert, const char *key, ibpt_diag_t *diag);
void *ibpt_tls_client_context(const char *ca_file, ibpt_diag_t *diag);
void ibpt_tls_context_free(void *ctx);

/* A session. A client checks that the peer's certificate names
 * `peer_host` (an IP address or a host name). Free with ibpt_tls_free. */
ibpt_tls_t *ibpt_tls_new(void *ctx, int server, const char *peer_host);
void ibpt_tls_free(ibpt_tls_t *t);
int ibpt_tls_established(const ibpt_tls_t *t);

/* Plaintext handler; a non-zero return stops ibpt_tls_feed with it. */
typedef int (*ibpt_tls_plain_cb)(void *user, const char *data, size_t len);

/* Takes ciphertext from the network; calls `cb` with plaintext. Returns 0
 * or a negative code (handshake or verification failure, with a reason). */
int ibpt_tls_feed(ibpt_tls_t *t, const char *data, size_t len, ibpt_tls_plain_cb cb, void *user,
                  ibpt_diag_t *diag);
/* Queues plaintext to send (held until the handshake is done). */
int ibpt_tls_write(ibpt_tls_t *t, const void *data, size_t len, ibpt_diag_t *diag);
/* Ciphertext waiting for the network, as a malloc'ed buffer (len 0 if
 * none); send it after every feed and write. */
int ibpt_tls_take_output(ibpt_tls_t *t, ibpt_buf_t *out);

#endif
