/* SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), small and dependency-free, for the
 * proxy's challenge-response handshake (orchestration/remote/protocol.py). Written for
 * odin-cosim from the standard's text; checked against Python's hashlib and hmac
 * (tests/test_remote_native.py). */
#ifndef OCP_SHA256_H
#define OCP_SHA256_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    uint32_t h[8];
    uint64_t length;      /* bytes hashed so far */
    unsigned char block[64];
    size_t used;          /* bytes in block */
} ocp_sha256;

void ocp_sha256_init(ocp_sha256 *s);
void ocp_sha256_update(ocp_sha256 *s, const void *data, size_t n);
void ocp_sha256_final(ocp_sha256 *s, unsigned char out[32]);
void ocp_hmac_sha256(const unsigned char *key, size_t key_len, const unsigned char *msg,
                     size_t msg_len, unsigned char out[32]);
/* 1 if the n bytes of a and b are equal, in time independent of where they differ */
int ocp_equal_ct(const unsigned char *a, const unsigned char *b, size_t n);

#endif
