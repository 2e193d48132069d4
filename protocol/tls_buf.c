/*
 * TLS over buffers (OpenSSL with memory BIOs): ciphertext from the network
 * goes in, plaintext comes out through a callback; plaintext to send goes
 * in, ciphertext to put on the network comes out. No sockets here: the
 * daemon's and the worker's event loops move the bytes.
 */
#include <openssl/err.h>
#include <openssl/ssl.h>
#include <openssl/x509v3.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/protocol.h"

/* Plaintext queued before the handshake ends: a few frames at most (a
 * worker's HELLO). */
#define TLS_PENDING_MAX (1u << 20)

struct ibpt_tls {
  SSL *ssl;
  BIO *in, *out;
  char *pending;
  size_t pending_len;
  int done;
};

static int tls_error(ibpt_diag_t *diag, const char *what) {
  char buf[256] = "";
  unsigned long e = ERR_get_error();
  if (e) ERR_error_string_n(e, buf, sizeof(buf));
  ERR_clear_error();
  return ibpt_diag_set(diag, IBPT_EIO, "TLS: %s%s%s", what, buf[0] ? ": " : "", buf);
}

void *ibpt_tls_server_context(const char *cert, const char *key, ibpt_diag_t *diag) {
  SSL_CTX *ctx = SSL_CTX_new(TLS_server_method());
  if (!ctx) {
    tls_error(diag, "cannot create a context");
    return NULL;
  }
  SSL_CTX_set_min_proto_version(ctx, TLS1_2_VERSION);
  if (SSL_CTX_use_certificate_chain_file(ctx, cert) != 1 ||
      SSL_CTX_use_PrivateKey_file(ctx, key, SSL_FILETYPE_PEM) != 1 || SSL_CTX_check_private_key(ctx) != 1) {
    tls_error(diag, "cannot load the certificate and key");
    SSL_CTX_free(ctx);
    return NULL;
  }
  return ctx;
}

void *ibpt_tls_client_context(const char *ca_file, ibpt_diag_t *diag) {
  SSL_CTX *ctx = SSL_CTX_new(TLS_client_method());
  if (!ctx) {
    tls_error(diag, "cannot create a context");
    return NULL;
  }
  SSL_CTX_set_min_proto_version(ctx, TLS1_2_VERSION);
  SSL_CTX_set_verify(ctx, SSL_VERIFY_PEER, NULL);
  int ok = ca_file ? SSL_CTX_load_verify_locations(ctx, ca_file, NULL) : SSL_CTX_set_default_verify_paths(ctx);
  if (ok != 1) {
    tls_error(diag, "cannot load the CA certificates");
    SSL_CTX_free(ctx);
    return NULL;
  }
  return ctx;
}

void ibpt_tls_context_free(void *ctx) { SSL_CTX_free(ctx); }

ibpt_tls_t *ibpt_tls_new(void *ctx, int server, const char *peer_host) {
  ibpt_tls_t *t = calloc(1, sizeof(*t));
  if (!t) return NULL;
  t->ssl = SSL_new(ctx);
  t->in = BIO_new(BIO_s_mem());
  t->out = BIO_new(BIO_s_mem());
  if (!t->ssl || !t->in || !t->out) {
    if (t->ssl) SSL_free(t->ssl);
    else {
      BIO_free(t->in);
      BIO_free(t->out);
    }
    free(t);
    return NULL;
  }
  SSL_set_bio(t->ssl, t->in, t->out);
  if (server) {
    SSL_set_accept_state(t->ssl);
  } else {
    SSL_set_connect_state(t->ssl);
    if (peer_host) {
      /* The daemon's certificate must name the address we dialled. */
      X509_VERIFY_PARAM *p = SSL_get0_param(t->ssl);
      if (X509_VERIFY_PARAM_set1_ip_asc(p, peer_host) != 1) {
        X509_VERIFY_PARAM_set1_host(p, peer_host, 0);
        SSL_set_tlsext_host_name(t->ssl, peer_host);
      }
    }
    SSL_do_handshake(t->ssl); /* produces the ClientHello */
  }
  return t;
}

void ibpt_tls_free(ibpt_tls_t *t) {
  if (!t) return;
  SSL_free(t->ssl); /* frees both BIOs */
  free(t->pending);
  free(t);
}

int ibpt_tls_established(const ibpt_tls_t *t) { return t->done; }

static int write_plain(ibpt_tls_t *t, const char *data, size_t len, ibpt_diag_t *diag) {
  while (len > 0) {
    int n = SSL_write(t->ssl, data, len > (1u << 30) ? (1 << 30) : (int)len);
    if (n <= 0) return tls_error(diag, "write failed");
    data += n;
    len -= (size_t)n;
  }
  return 0;
}

int ibpt_tls_feed(ibpt_tls_t *t, const char *data, size_t len, ibpt_tls_plain_cb cb, void *user,
                  ibpt_diag_t *diag) {
  if (len > 0 && BIO_write(t->in, data, (int)len) != (int)len) return tls_error(diag, "out of memory");
  if (!t->done) {
    int r = SSL_do_handshake(t->ssl);
    if (r != 1) {
      int e = SSL_get_error(t->ssl, r);
      if (e == SSL_ERROR_WANT_READ || e == SSL_ERROR_WANT_WRITE) return 0;
      long v = SSL_get_verify_result(t->ssl);
      if (v != X509_V_OK)
        return ibpt_diag_set(diag, IBPT_EIO, "TLS: the peer's certificate does not verify: %s",
                             X509_verify_cert_error_string(v));
      return tls_error(diag, "handshake failed");
    }
    t->done = 1;
    if (t->pending_len) {
      int err = write_plain(t, t->pending, t->pending_len, diag);
      free(t->pending);
      t->pending = NULL;
      t->pending_len = 0;
      if (err) return err;
    }
  }
  char buf[16384];
  for (;;) {
    int n = SSL_read(t->ssl, buf, sizeof(buf));
    if (n > 0) {
      int rc = cb(user, buf, (size_t)n);
      if (rc) return rc;
      continue;
    }
    int e = SSL_get_error(t->ssl, n);
    if (e == SSL_ERROR_WANT_READ || e == SSL_ERROR_WANT_WRITE) return 0;
    if (e == SSL_ERROR_ZERO_RETURN) return ibpt_diag_set(diag, IBPT_EIO, "TLS: the peer closed the session");
    return tls_error(diag, "read failed");
  }
}

int ibpt_tls_write(ibpt_tls_t *t, const void *data, size_t len, ibpt_diag_t *diag) {
  if (t->done) return write_plain(t, data, len, diag);
  if (t->pending_len + len > TLS_PENDING_MAX)
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "TLS: too much to send before the handshake");
  char *grown = realloc(t->pending, t->pending_len + len);
  if (!grown) return IBPT_ENOMEM;
  memcpy(grown + t->pending_len, data, len);
  t->pending = grown;
  t->pending_len += len;
  return 0;
}

int ibpt_tls_take_output(ibpt_tls_t *t, ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  size_t n = BIO_ctrl_pending(t->out);
  if (n == 0) return 0;
  out->base = malloc(n);
  if (!out->base) return IBPT_ENOMEM;
  int r = BIO_read(t->out, out->base, (int)n);
  out->len = r > 0 ? (size_t)r : 0;
  return 0;
}
