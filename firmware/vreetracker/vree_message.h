/* Wire messages of the tracker (design "Wire protocol"; vreelab/net/protocol.py) and its 64-bit clock.
 *
 *   Quat:<seq>,<t_us>,<w>,<x>,<y>,<z>;                               ports base+1 .. base+4
 *   Raw:<seq>,<t_us>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>,<mx>,<my>,<mz>;    port base+0 (tracker ID 0)
 *
 * Numbers are plain decimals with six decimals (no exponent, no nan/inf); the formatter is
 * integer arithmetic, so it needs no printf float support. C99; compiles as C++ too. */
#ifndef VREE_MESSAGE_H
#define VREE_MESSAGE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Largest datagram (design: at most 256 bytes). */
#define VREE_MESSAGE_MAX 256

/* Format a message into buf (size bytes); returns its length, or -1 if a value is not finite or
 * too large for the format (|v| >= 1e9), or the buffer is too small: then nothing is sent, but
 * the sequence number is used all the same (the receiver sees the gap). */
int vree_format_quat(char *buf, size_t size, uint32_t seq, uint64_t t_us, const float q[4]);
int vree_format_raw(char *buf, size_t size, uint32_t seq, uint64_t t_us, const float acc[3],
                    const float gyr[3], const float mag[3]);

/* 64-bit microseconds from a wrapping 32-bit micros(): call at least once per 71 minutes. */
typedef struct {
    uint32_t last;
    uint32_t wraps;
} vree_clock;

void vree_clock_init(vree_clock *clock, uint32_t micros_now);
uint64_t vree_clock_us(vree_clock *clock, uint32_t micros_now);

/* The UDP port of a tracker ID (0: raw samples; 1-4: left hand, left foot, right hand, right
 * foot), or 0 for an ID outside 0-4. */
uint16_t vree_port_of_id(uint16_t base_port, int id);

#ifdef __cplusplus
}
#endif

#endif
