/*
 * Private to ibpt-daemon: the HTTP request-rate limit per client address,
 * a token bucket per address in a fixed table (no allocation per client).
 */
#ifndef IBPT_DAEMON_RATELIMIT_H
#define IBPT_DAEMON_RATELIMIT_H

#include <stdint.h>
#include <sys/socket.h>

/* Buckets held at once: far more client addresses than one daemon serves
 * within the two seconds a bucket takes to fill again, in 128 KiB. */
#define RATE_SLOTS 4096
/* Slots an address may land in (open addressing): a few cache lines. */
#define RATE_PROBE 8
/* Shared buckets for addresses that find no free slot among theirs while
 * the table is flooded; they are never reset, so a flood of new addresses
 * shares a few buckets instead of refilling anyone's. */
#define RATE_OVERFLOW 64
/* Bytes of a key: the family and the IPv4 address, or the IPv6 /64 (one
 * host's share of a network; an attacker gets a whole /64 for free). */
#define RATE_KEY_LEN 9

typedef struct {
  uint8_t key[RATE_KEY_LEN];
  uint8_t used;
  double tokens;
  uint64_t last_ms;
} rate_bucket_t;

typedef struct {
  uint64_t seed; /* hash seed, so that colliding addresses cannot be chosen ahead */
  rate_bucket_t slots[RATE_SLOTS];
  rate_bucket_t overflow[RATE_OVERFLOW];
} rate_table_t;

/* Empties the table; `seed` keys its hash. */
void rate_init(rate_table_t *t, uint64_t seed);

/*
 * Takes one request's token for the address `sa` (AF_INET or AF_INET6;
 * others share one key) at time `now_ms`, with `rate` tokens per second
 * and room for two seconds' worth. Returns 1 when the request may go on,
 * 0 when the address is over its rate. A bucket is only ever given to
 * another address once it is full again (as a new one would be), so no
 * collision refills a bucket.
 */
int rate_take(rate_table_t *t, const struct sockaddr *sa, double rate, uint64_t now_ms);

#endif
