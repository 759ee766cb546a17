//! `report.html` in a real browser: Debian's Chromium, headless, opens the
//! page a run writes; it must load without console errors or failed
//! resources, and its screenshot must show the renders and plots (not a
//! blank page). Without Chromium the test fails and says so (`.ci/run`
//! installs it): a page no browser opened is not a passed test.

use super::common::matchfuse;
use std::process::Command;

const SCENE: &str = "name: page\nsource:\n  synthetic:\n    seed: 31\n    frames: 24\n    camera: {width: 160, height: 120, fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5}\noutput: out\noverrides:\n  fragment: {frames: 8}\n";

fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| Command::new(b).arg("--version").output().is_ok_and(|o| o.status.success()))
}

#[test]
fn the_report_page_opens_in_headless_chromium_without_errors_and_is_not_blank() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("s.yaml"), SCENE).unwrap();
    let o = matchfuse(&["run", "s.yaml"], tmp.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let page = tmp.path().join("out/report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    assert_eq!(html.matches("<img ").count(), 3, "three mesh views");
    assert_eq!(html.matches("<svg ").count(), 3, "trajectory, fragment graph, stage times");
    assert!(!html.contains("<script") && !html.contains("src=\"http"), "self-contained");

    let Some(browser) = chromium() else {
        panic!("Chromium not found (Debian's `chromium`; .ci/run installs it): the page was not opened, so this test is not passed");
    };
    let shot = tmp.path().join("shot.png");
    let out = Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--window-size=1400,1800"])
        .args(["--enable-logging=stderr", "--log-level=0"])
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let log = String::from_utf8_lossy(&out.stderr);
    let errors: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("CONSOLE") || l.contains("Failed to load resource") || l.contains("Uncaught"))
        .collect();
    assert!(errors.is_empty(), "console errors: {errors:?}");
    let img = image::open(&shot).unwrap().to_rgb8();
    let (w, h) = img.dimensions();
    let inked = img.pixels().filter(|p| p.0.iter().any(|&c| c < 200)).count();
    let mut colours: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    colours.sort_unstable();
    colours.dedup();
    assert!(inked as f64 > 0.02 * (w * h) as f64, "screenshot nearly blank: {inked} of {} pixels inked", w * h);
    assert!(colours.len() > 200, "screenshot has only {} colours", colours.len());
}
