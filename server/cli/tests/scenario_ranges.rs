//! A scenario number out of its range, sent over the JSON API: refused with 400 naming the
//! key and its line and column in the scenario text.

mod common;

use common::{Server, data_dir};
use serde_json::json;

#[test]
fn a_scenario_number_out_of_range_is_refused_over_the_api_with_its_key_line_and_column() {
    let data = data_dir("scenario-ranges");
    let s = Server::start(&data, &["--no-demo"]);
    let cases = [
        // (scenario, the `line:column:` expected, the key named)
        (
            "[[asset]]\nname = \"fox\"\nfile = \"Fox.glb\"\n[[character]]\nname = \"a\"\nasset = \"fox\"\nposition = [0.0, 2e4, 0.0]\n",
            ":7:12:",
            "position",
        ),
        (
            "[[asset]]\nname = \"fox\"\nfile = \"Fox.glb\"\nscale = 1e4\n",
            ":4:9:",
            "scale",
        ),
        (
            "[[asset]]\nname = \"fox\"\nfile = \"Fox.glb\"\n[[character]]\nname = \"a\"\nasset = \"fox\"\nposition = [0.0, 0.0, 0.0, 1.0]\n",
            ":7:",
            "position",
        ),
    ];
    for (scenario, at, key) in cases {
        let body = json!({ "name": "x", "scenario": scenario }).to_string();
        let (st, v) = s.http("POST", "/v1/scenes", Some(&s.admin), Some(body.as_bytes()));
        assert_eq!(st, 400, "{scenario}: {v}");
        assert_eq!(v["error"]["status"], "INVALID_ARGUMENT", "{v}");
        let m = v["error"]["message"].as_str().unwrap();
        assert!(m.contains(at) && m.contains(key), "{at} {key}: {m}");
    }
    let v = s.get_ok("/v1/scenes", &s.admin);
    assert!(v["scenes"].as_array().unwrap().is_empty(), "{v}");
}
