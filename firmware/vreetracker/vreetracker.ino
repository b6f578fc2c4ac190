/* VreeTracker: the 6DoF tracker's orientation firmware (thesis 5.1.2, 5.2.3, Fig. 5.10, 5.12).
 *
 * Adafruit Feather HUZZAH ESP8266 + NXP Precision 9-DoF breakout (FXOS8700 accelerometer and
 * magnetometer, FXAS21002C gyroscope). At start: sensors, magnetometer calibration (from
 * mag_calibration.h), WiFi, tracker ID from the rotary encoder. Then at VREE_RATE_HZ: read the
 * sensors, run the orientation filter, send one UDP datagram on the ID's port:
 *   ID 1-4: Quat:<seq>,<t_us>,<w>,<x>,<y>,<z>;   (sensor to ENU, or to the wall with alignment.h)
 *   ID 0:   Raw:<seq>,<t_us>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>,<mx>,<my>,<mz>;   (uncalibrated, SI)
 * Every sample takes the next sequence number, also one that is not sent (sensor read error,
 * non-finite value, WiFi down): the receiver sees the gap. t_us is a 64-bit microsecond count.
 *
 * Libraries: Adafruit FXOS8700 and Adafruit FXAS21002C (2.x), Adafruit Unified Sensor; board
 * package esp8266 (ESP8266WiFi, WiFiUdp). See firmware/README.md. */
#include <ESP8266WiFi.h>
#include <WiFiUdp.h>
#include <Wire.h>
#include <Adafruit_Sensor.h>
#include <Adafruit_FXAS21002C.h>
#include <Adafruit_FXOS8700.h>
#include <math.h>

#include "config.h"
#include "mag_calibration.h"
#include "alignment.h"
#include "vree_counters.h"
#include "vree_fusion.h"
#include "vree_message.h"

VreeCounters vree_counters;

static Adafruit_FXOS8700 accelmag(0x8700A, 0x8700B);
static Adafruit_FXAS21002C gyro(0x0021002C);
static WiFiUDP udp;

static vf_filter filter;
static vf_mahony mahony;
static vree_clock clock64;

#ifdef VREE_ALIGNMENT_Q
static const float alignment_q[4] = VREE_ALIGNMENT_Q;
#endif

static int tracker_id = -1;
static uint16_t port = 0;
static bool sensors_ready = false;
static bool online = false;
static uint32_t period_us = 0;
static uint32_t next_due_us = 0;
static uint32_t last_attempt_ms = 0;
static uint32_t last_report_ms = 0;
static uint32_t last_sensor_attempt_ms = 0;
static uint32_t next_seq = 0;
static uint64_t last_sample_us = 0;
static bool have_last_sample = false;

static int read_tracker_id()
{
    const int pins[3] = {VREE_ID_PIN_0, VREE_ID_PIN_1, VREE_ID_PIN_2};
    int id = 0;
    for (int k = 0; k < 3; k++) {
        pinMode(pins[k], INPUT_PULLUP);
    }
    delay(2);  // pull-ups settle
    for (int k = 0; k < 3; k++) {
        if (digitalRead(pins[k]) == LOW) id |= 1 << k;
    }
    return id;
}

static bool start_sensors()
{
    if (!accelmag.begin() || !gyro.begin()) return false;
    // The ranges the filter's saturation checks assume (vreelab.inertial.ComplementaryParameters).
    accelmag.setAccelRange(ACCEL_RANGE_8G);
    accelmag.setSensorMode(HYBRID_MODE);
    accelmag.setOutputDataRate(ODR_400HZ);  // 200 Hz per sensor in hybrid mode, above VREE_RATE_HZ
    gyro.setRange(GYRO_RANGE_2000DPS);
    return true;
}

static void start_wifi()
{
    WiFi.persistent(false);  // do not wear the flash with the credentials on every start
    WiFi.mode(WIFI_STA);
    WiFi.setAutoReconnect(true);
    WiFi.begin(VREE_WIFI_SSID, VREE_WIFI_PASSWORD);
}

// Keeps WiFi up: notices a loss and tries again every VREE_RECONNECT_INTERVAL_MS.
static void maintain_wifi(uint32_t now_ms)
{
    if (WiFi.status() == WL_CONNECTED) {
        if (!online) {
            online = true;
            vree_counters.wifi_connects++;
            Serial.print("wifi: connected, ");
            Serial.println(WiFi.localIP());
        }
        return;
    }
    if (online) {
        online = false;
        last_attempt_ms = now_ms;  // the station reconnects by itself first
        Serial.println("wifi: lost");
    }
    if ((uint32_t)(now_ms - last_attempt_ms) >= VREE_RECONNECT_INTERVAL_MS) {
        last_attempt_ms = now_ms;
        vree_counters.wifi_attempts++;
        WiFi.disconnect();
        WiFi.begin(VREE_WIFI_SSID, VREE_WIFI_PASSWORD);
    }
}

static bool finite3(const float v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

static void send_datagram(uint32_t seq, const char *data, int length)
{
    if (WiFi.status() != WL_CONNECTED) {
        vree_counters.offline++;
        VREE_TRACE(seq, "offline");
        return;
    }
    if (!udp.beginPacket(VREE_RECEIVER_HOST, port)
        || udp.write(reinterpret_cast<const uint8_t *>(data), (size_t)length) != (size_t)length
        || !udp.endPacket()) {
        vree_counters.send_errors++;
        VREE_TRACE(seq, "send_error");
        return;
    }
    vree_counters.sent++;
    VREE_TRACE(seq, "sent");
}

// One sample: read, filter, send. Uses one sequence number whatever happens.
static void track_sample(uint64_t t_us)
{
    const uint32_t seq = next_seq++;
    vree_counters.samples++;
    sensors_event_t a, m, g;
    if (!sensors_ready || !accelmag.getEvent(&a, &m) || !gyro.getEvent(&g)) {
        vree_counters.read_errors++;
        VREE_TRACE(seq, "read_error");
        return;
    }
    const float acc[3] = {a.acceleration.x, a.acceleration.y, a.acceleration.z};
    const float gyr[3] = {g.gyro.x, g.gyro.y, g.gyro.z};
    const float mag_raw[3] = {m.magnetic.x, m.magnetic.y, m.magnetic.z};
    const float dt = have_last_sample ? (float)(t_us - last_sample_us) * 1e-6f
                                      : (float)(1.0 / (double)(VREE_RATE_HZ));
    last_sample_us = t_us;
    have_last_sample = true;
    const bool finite = finite3(acc) && finite3(gyr) && finite3(mag_raw);

    char message[VREE_MESSAGE_MAX];
    int length;
    if (tracker_id == 0) {
        length = vree_format_raw(message, sizeof message, seq, t_us, acc, gyr, mag_raw);
    } else {
        float mag[3], q[4];
        // m_cal = MAG_SOFT_IRON * (m_raw - MAG_HARD_IRON) (mag_calibration.h, written by vreelab magcal)
        const float d[3] = {mag_raw[0] - MAG_HARD_IRON[0], mag_raw[1] - MAG_HARD_IRON[1],
                            mag_raw[2] - MAG_HARD_IRON[2]};
        for (int r = 0; r < 3; r++) {
            mag[r] = MAG_SOFT_IRON[r][0] * d[0] + MAG_SOFT_IRON[r][1] * d[1] + MAG_SOFT_IRON[r][2] * d[2];
        }
        if (VREE_FILTER_MAHONY) {
            vf_mahony_update(&mahony, gyr, acc, mag, dt, q);
        } else {
            vf_update(&filter, gyr, acc, mag, dt, q);  // skips a non-finite sensor by its own rules
        }
#ifdef VREE_ALIGNMENT_Q
        float aligned[4];
        vf_quat_multiply(alignment_q, q, aligned);
        for (int k = 0; k < 4; k++) q[k] = aligned[k];
#endif
        // A sample with a non-finite value is not a measurement: its orientation is not sent.
        length = finite ? vree_format_quat(message, sizeof message, seq, t_us, q) : -1;
    }
    if (length < 0) {
        vree_counters.invalid++;
        VREE_TRACE(seq, "invalid");
        return;
    }
    send_datagram(seq, message, length);
}

static void report(uint32_t now_ms)
{
    if ((uint32_t)(now_ms - last_report_ms) < 10000u) return;
    last_report_ms = now_ms;
    Serial.printf("id %d port %u: samples %u sent %u read_errors %u invalid %u offline %u send_errors %u\n",
                  tracker_id, (unsigned)port, (unsigned)vree_counters.samples, (unsigned)vree_counters.sent,
                  (unsigned)vree_counters.read_errors, (unsigned)vree_counters.invalid,
                  (unsigned)vree_counters.offline, (unsigned)vree_counters.send_errors);
}

void setup()
{
    Serial.begin(115200);
    Wire.begin();
    sensors_ready = start_sensors();
    if (!sensors_ready) Serial.println("sensors: FXOS8700/FXAS21002C not found, retrying");
    vf_init(&filter, 0);
    vf_mahony_init(&mahony, 0.5, 0.0, 0);
    start_wifi();
    const uint32_t wifi_start = millis();
    while (WiFi.status() != WL_CONNECTED && (uint32_t)(millis() - wifi_start) < VREE_SETUP_WIFI_TIMEOUT_MS) {
        delay(100);
    }
    tracker_id = read_tracker_id();
    port = vree_port_of_id(VREE_BASE_PORT, tracker_id);
    Serial.printf("vreetracker: id %d, port %u, %d Hz\n", tracker_id, (unsigned)port, (int)(VREE_RATE_HZ));
    if (!port) Serial.println("vreetracker: encoder ID outside 0-4, not sending");
    period_us = (uint32_t)(1000000u / (uint32_t)(VREE_RATE_HZ));
    const uint32_t now = micros();
    vree_clock_init(&clock64, now);
    next_due_us = now;
    last_attempt_ms = last_report_ms = last_sensor_attempt_ms = millis();
}

void loop()
{
    const uint32_t now = micros();
    const uint64_t now64 = vree_clock_us(&clock64, now);  // extends micros() past its 71.6 min wrap
    const uint32_t now_ms = millis();
    maintain_wifi(now_ms);
    report(now_ms);
    if (!port) {
        delay(100);
        return;
    }
    if (!sensors_ready && (uint32_t)(now_ms - last_sensor_attempt_ms) >= 1000u) {
        last_sensor_attempt_ms = now_ms;
        sensors_ready = start_sensors();
    }
    if ((int32_t)(now - next_due_us) < 0) return;  // not yet due
    next_due_us += period_us;
    if ((int32_t)(now - next_due_us) >= 0) next_due_us = now + period_us;  // fell behind: no burst
    track_sample(now64);
}
