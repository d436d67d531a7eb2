/**
 * How often the viewer asks for poses: every tick, or every n-th (`rate_divisor`) when the
 * scene has so many characters that decoding every tick would crowd out drawing (the decoder
 * runs on the page's main thread). Frames in between are interpolated.
 */

/** The divisors the server accepts (docs/service.md, Streaming). */
export const RATE_DIVISORS = [1, 2, 3, 4, 6] as const;

/**
 * Character poses decoded per second at most: about a quarter of a 2-core machine's main
 * thread with the exact profile's range decoder (200 Foxes every tick at 60 Hz would be 12,000).
 */
export const DECODED_POSES_PER_S = 3000;

/** The least divisor that keeps `characters` × `tickRateHz` / divisor within `DECODED_POSES_PER_S` (6 at most). */
export function rateDivisorFor(characters: number, tickRateHz: number): number {
  for (const d of RATE_DIVISORS) if ((characters * tickRateHz) / d <= DECODED_POSES_PER_S) return d;
  return 6;
}
