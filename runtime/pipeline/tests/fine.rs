//! temp
use unicorrn_pipeline::fine::*;
#[test]
fn refcheck() {
    let s = std::fs::read_to_string("/tmp/refc2f/cases.txt").expect("cases");
    let mut lines = s.lines();
    let mut n_case = 0; let mut bad = 0;
    while let Some(h) = lines.next() {
        let f: Vec<&str> = h.split_whitespace().collect();
        let u = |i: usize| f[i].parse::<usize>().expect("u");
        let (w1,h1,w2,h2,ww,wh) = (u(0),u(1),u(2),u(3),u(4),u(5));
        let ov: f64 = f[6].parse().expect("f"); let cov: f64 = f[7].parse().expect("f");
        let n = u(8);
        let mut q = vec![]; let mut c = vec![];
        for _ in 0..n { let v: Vec<f64> = lines.next().expect("l").split_whitespace().map(|x| x.parse().expect("p")).collect(); q.push([v[0],v[1]]); c.push([v[2],v[3]]); }
        let m: usize = lines.next().expect("m").parse().expect("m");
        let mut exp = vec![];
        for _ in 0..m { let v: Vec<usize> = lines.next().expect("l").split_whitespace().map(|x| x.parse().expect("p")).collect(); exp.push(CropPair{img1: Window{x0:v[0],y0:v[1]}, img2: Window{x0:v[2],y0:v[3]}}); }
        let got = plan_crops(&q, &c, (w1,h1), (w2,h2), (ww,wh), &FineOptions{coverage: cov, overlap: ov}).expect("plan");
        n_case += 1;
        if got != exp { bad += 1; eprintln!("case {n_case}: {h}\n got {got:?}\n exp {exp:?}"); }
    }
    eprintln!("{n_case} cases, {bad} bad");
    assert_eq!(bad, 0);
}
