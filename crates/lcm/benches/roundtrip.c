/* Minimal C reference for the binding's round-trip benchmark: publish a message of N bytes
 * on a udpm URL and handle until this same process has received it, ITER times; prints
 * the mean round trip in ns. Build: gcc -O2 roundtrip.c $(pkg-config --cflags --libs lcm) */
#include <lcm/lcm.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static int received;

static void on_msg(const lcm_recv_buf_t *rbuf, const char *channel, void *user) {
    (void)channel; (void)user;
    if (rbuf->data_size > 0) received++;
}

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e9 + ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 4) { fprintf(stderr, "usage: %s URL BYTES ITER\n", argv[0]); return 2; }
    int size = atoi(argv[2]), iter = atoi(argv[3]);
    lcm_t *lcm = lcm_create(argv[1]);
    if (!lcm) { fprintf(stderr, "lcm_create failed\n"); return 1; }
    lcm_subscribe(lcm, "RT", on_msg, NULL);
    char *buf = calloc(1, size);
    for (int warm = 0; warm < 100; warm++) {
        int want = received + 1;
        lcm_publish(lcm, "RT", buf, size);
        while (received < want) lcm_handle_timeout(lcm, 1000);
    }
    double t0 = now_ns();
    for (int i = 0; i < iter; i++) {
        int want = received + 1;
        buf[0] = (char)i;
        lcm_publish(lcm, "RT", buf, size);
        while (received < want)
            if (lcm_handle_timeout(lcm, 1000) <= 0) { fprintf(stderr, "lost a message\n"); return 1; }
    }
    printf("%.0f\n", (now_ns() - t0) / iter);
    lcm_destroy(lcm);
    return 0;
}
