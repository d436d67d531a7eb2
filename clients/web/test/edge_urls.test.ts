// edgeUrls: a PoseStream over several edges asks each edge it connects to for its ticket
// and moves to the next edge on every reconnect.
import { describe, expect, it } from "vitest";
import { edgeUrls } from "../src/index.js";

describe("edgeUrls", () => {
  it("goes round the edges, each connection with a ticket from the edge it opens", async () => {
    const asked: string[] = [];
    const url = edgeUrls(["http://10.0.0.1:8080/", "https://edge-2.example:443"], "sc_1 x", async (base) => {
      asked.push(base);
      return `t${asked.length}&`;
    });
    expect(await url(0)).toBe("ws://10.0.0.1:8080/v1/scenes/sc_1%20x/stream?ticket=t1%26");
    expect(await url(1)).toBe("wss://edge-2.example:443/v1/scenes/sc_1%20x/stream?ticket=t2%26");
    expect(await url(2)).toBe("ws://10.0.0.1:8080/v1/scenes/sc_1%20x/stream?ticket=t3%26");
    expect(asked).toEqual(["http://10.0.0.1:8080", "https://edge-2.example:443", "http://10.0.0.1:8080"]);
  });

  it("refuses an empty list", () => {
    expect(() => edgeUrls([], "s", async () => "t")).toThrow(/at least one edge/);
  });
});
