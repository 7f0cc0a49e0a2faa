fn main() {
    for f in std::env::args().skip(1) {
        let s = std::fs::read_to_string(&f).unwrap();
        match modeldesc::ModelDescription::from_xml(&s) {
            Ok(md) => {
                println!("{}", md.to_xml());
                for v in modeldesc::validate(&md) {
                    println!("V {v}");
                }
            }
            Err(e) => println!("ERR {e} {:?} {:?}", e.line, e.column),
        }
    }
}
