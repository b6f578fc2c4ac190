/* Configuration of the tracker: WiFi, receiver, rate, filter, pins. Edit before flashing.
 * Every value can also be set on the compiler command line (-DVREE_RATE_HZ=75). */
#ifndef VREE_CONFIG_H
#define VREE_CONFIG_H

/* WiFi network and the receiver (the PC running the game engine or `vreelab receive`). */
#ifndef VREE_WIFI_SSID
#define VREE_WIFI_SSID "vreeclimber"
#endif
#ifndef VREE_WIFI_PASSWORD
#define VREE_WIFI_PASSWORD "change-me"
#endif
#ifndef VREE_RECEIVER_HOST
#define VREE_RECEIVER_HOST "192.168.0.10"
#endif
/* Port of tracker ID 0 (raw samples); ID 1-4 send on base+1 .. base+4 (design: 2000, 2001-2004). */
#ifndef VREE_BASE_PORT
#define VREE_BASE_PORT 2000
#endif

/* Messages per second (thesis 6.3.1: about 75 Hz). The sensors are read at this rate too. */
#ifndef VREE_RATE_HZ
#define VREE_RATE_HZ 100
#endif
/* 0: the complementary filter (vreelab.inertial.ComplementaryFilter); 1: the thesis' Mahony filter. */
#ifndef VREE_FILTER_MAHONY
#define VREE_FILTER_MAHONY 0
#endif
/* While WiFi is down, a new connection attempt every this many milliseconds. */
#ifndef VREE_RECONNECT_INTERVAL_MS
#define VREE_RECONNECT_INTERVAL_MS 5000
#endif
/* Wait this long for WiFi in setup() before starting to track (messages need WiFi; the filter not). */
#ifndef VREE_SETUP_WIFI_TIMEOUT_MS
#define VREE_SETUP_WIFI_TIMEOUT_MS 10000
#endif

/* Rotary encoder (binary coded, common to GND): the bits of the tracker ID, least significant
 * first, on GPIOs with internal pull-ups; a closed contact reads LOW = bit set. GPIO 4/5 are the
 * I2C bus; 0, 2 and 15 are boot-mode pins and stay free. */
#ifndef VREE_ID_PIN_0
#define VREE_ID_PIN_0 12
#endif
#ifndef VREE_ID_PIN_1
#define VREE_ID_PIN_1 13
#endif
#ifndef VREE_ID_PIN_2
#define VREE_ID_PIN_2 14
#endif

/* Per-sample hook (seq, status name); empty on the tracker, the host build logs it. */
#ifndef VREE_TRACE
#define VREE_TRACE(seq, status) ((void)0)
#endif

#endif
